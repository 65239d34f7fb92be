"""A vehicle that falls behind in realtime mode skips to the newest ego step with the newest
broadcasts (docs/design/lockstep.md, "A vehicle that falls behind"); lockstep keeps a slot one past
its limit until the limit reaches it (a restarted vehicle) and refuses one further ahead, which the
world cannot have sent; a copy from any other publisher is still refused.

In one process: a real rclpy node named ``world`` publishes on the vehicle's topics as the world
does (broadcasts of slot j before the ego state of step j), and a real ``VehicleController`` takes
them through its own intake, bound to that node's gids by the graph.
"""

from __future__ import annotations

import time

import pytest
from conftest import CONFIG
from test_ros_runtime import live  # noqa: F401  (the fixture)

from platoon_ros import codec
from platoon_ros.scenario import load_scenario

SCENARIO = CONFIG / "paper" / "sim1_1_ovm_a2p4.yaml"  # OVM: vehicle 1 reads vehicle 2 only
BASE = ["vehicles.count=4", "road.length=88", "simulation.duration=3"]


def _until(cond, what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


@pytest.fixture
def graph():
    """(start(time_mode) -> (controller, publish_ego, publish_broadcast, commands)): vehicle 1 on a
    node of its own domain, bound to a stand-in world's publishers, its command topic matched."""
    import rclpy
    from platoon_msgs.msg import AccelerationCommand, VehicleState, WorldEvent

    from platoon_ros.model.platoon import Platoon
    from platoon_ros.ros import domain, qos
    from platoon_ros.ros.interface import VEHICLE_EVENTS_TOPIC, cmd_topic, ego_topic, position_topic
    from platoon_ros.ros.runtime import StopFlag
    from platoon_ros.ros.vehicle_controller import VehicleController

    lease = domain.acquire()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    nodes = []

    def start(time_mode: str):
        scenario = load_scenario(SCENARIO, [*BASE, f"simulation.time_mode={time_mode}"])
        world = rclpy.create_node("world", context=context)
        vehicle = rclpy.create_node("vehicle_1", context=context)
        nodes.extend([world, vehicle])
        ego = world.create_publisher(VehicleState, ego_topic(1), qos.EGO)
        pos = world.create_publisher(VehicleState, position_topic(2), qos.BROADCAST)
        cmds = world.create_subscription(AccelerationCommand, cmd_topic(1), lambda _m: None, qos.STEP, raw=True)
        world.create_subscription(WorldEvent, VEHICLE_EVENTS_TOPIC, lambda _m: None, qos.STEP, raw=True)
        c = VehicleController(vehicle, Platoon.from_scenario(scenario), 1, scenario)
        _until(lambda: c.inputs_matched() and c.bind(), "the vehicle never bound to the stand-in world")
        c.create_command_publisher()
        _until(lambda: cmds.get_publisher_count() > 0, "the command topic never matched")
        c._wait_world(StopFlag())

        def publish_ego(j: int) -> None:
            ego.handle.publish_raw(codec.encode_vehicle_state(j * 100_000_000, 1, 0.0, 10.0, 0.0, 0.0, j))

        def publish_broadcast(j: int, sender: int = 2, publisher=pos) -> None:
            publisher.handle.publish_raw(
                codec.encode_vehicle_state(j * 100_000_000, sender, 22.0 + 1.0 * j, 10.0, 0.0, 0.0, j)
            )

        def commands(expect: int) -> list[int]:
            """The steps of the commands the world's reader holds, once ``expect`` have come."""
            got: list[int] = []
            deadline = time.monotonic() + 10
            while len(got) < expect and time.monotonic() < deadline:
                while (m := cmds.handle.take_message(cmds.msg_type, True)) is not None:
                    got.append(codec.decode_command(m[0])[2])
                time.sleep(0.005)
            return got

        return c, publish_ego, publish_broadcast, commands

    yield start
    for node in nodes:
        node.destroy_node()
    context.try_shutdown()
    lease.close()


def _ready(c) -> None:
    """Until both of the vehicle's readers hold samples (the world's writes are delivered in order
    per writer; what arrived is checked by the assertions after)."""
    from platoon_ros.ros.runtime import Waiter

    for sub in (c.ego_sub, c.input_subs[2]):
        assert Waiter(c.node.context, [sub]).wait(5_000_000_000) == [sub]


def _answer_step_0(c, publish_ego, publish_broadcast, commands, stop) -> None:
    publish_broadcast(0)
    publish_ego(0)
    _until(lambda: c.take(c.ego_sub, 0) is False and c.ego is not None, "no ego state")
    _until(lambda: (c.take(c.input_subs[2], 2), c.complete.get(2, -1))[1] == 0, "no slot 0")
    c.try_answer(stop)
    assert commands(1) == [0] and c.next_step == 1


def test_a_realtime_vehicle_behind_takes_the_newest_ego_and_broadcasts_and_answers_that_step(graph):
    from platoon_ros.ros.runtime import StopFlag

    stop = StopFlag()
    c, publish_ego, publish_broadcast, commands = graph("realtime")
    _answer_step_0(c, publish_ego, publish_broadcast, commands, stop)
    # the vehicle was descheduled for three periods: the world published steps 1..3 in its order
    for j in (1, 2, 3):
        publish_broadcast(j)
        publish_ego(j)
    _ready(c)
    # worst order: the broadcasts taken before the ego states. Slot 3 is past ego 0 + 1: the vehicle
    # takes its waiting ego states first (step 3) and then holds slot 3
    c.take(c.input_subs[2], 2)
    assert c.ego[0] == 3 and c.complete[2] == 3
    assert c.receivers[2].held.position == 25.0  # slot 3's, the newest
    c.try_answer(stop)
    assert commands(1) == [3]  # steps 1 and 2 are past their deadline: not answered
    assert c.next_step == 4 and not c.refused

    # slot 4 before ego 4 (the world's order): held, and step 3 is not answered again
    publish_broadcast(4)
    _until(lambda: (c.take(c.input_subs[2], 2), c.complete.get(2, -1))[1] == 4, "no slot 4")
    c.try_answer(stop)
    publish_ego(4)
    _until(lambda: (c.take(c.ego_sub, 0), c.ego[0])[1] == 4, "no ego 4")
    c.try_answer(stop)
    assert commands(1) == [4] and not c.refused

    # what the world cannot have sent is still refused: slot 7 with no ego state past 4 waiting
    publish_broadcast(7)
    _until(lambda: (c.take(c.input_subs[2], 2), c.refused["ahead"])[1] == 1, "slot 7 never refused")
    assert c.complete[2] == 4 and c.receivers[2].held.position == 26.0


def test_a_realtime_vehicle_behind_answers_nothing_stale_when_a_newer_slot_is_in(graph):
    from platoon_ros.ros.runtime import StopFlag

    stop = StopFlag()
    c, publish_ego, publish_broadcast, commands = graph("realtime")
    _answer_step_0(c, publish_ego, publish_broadcast, commands, stop)
    publish_ego(1)  # ego 1 taken, then slots 1 and 2 arrive together (the vehicle missed step 1)
    _until(lambda: (c.take(c.ego_sub, 0), c.ego[0])[1] == 1, "no ego 1")
    publish_broadcast(1)
    publish_broadcast(2)
    _until(lambda: (c.take(c.input_subs[2], 2), c.complete.get(2, -1))[1] == 2, "no slot 2")
    c.try_answer(stop)  # step 1 is over (slot 2 is out): no command for it
    assert commands(0) == [] and c.next_step == 1
    publish_ego(2)
    _until(lambda: (c.take(c.ego_sub, 0), c.ego[0])[1] == 2, "no ego 2")
    c.try_answer(stop)
    assert commands(1) == [2] and not c.refused


def test_lockstep_still_refuses_a_slot_past_the_limit(graph):
    from platoon_ros.ros.runtime import StopFlag

    stop = StopFlag()
    c, publish_ego, publish_broadcast, commands = graph("lockstep")
    _answer_step_0(c, publish_ego, publish_broadcast, commands, stop)
    for j in (1, 2, 3):  # (the lockstep world never sends this: slot j + 1 waits for step j's commands)
        publish_broadcast(j)
        publish_ego(j)
    _ready(c)
    c.take(c.input_subs[2], 2)
    # ego 0 answered: the limit is slot 1. Slot 2, one past it, is kept (not used); slot 3 refused
    assert c.refused == {"ahead": 1} and c.complete[2] == 1 and len(c.parked[2]) == 1


def test_a_restarted_lockstep_vehicle_keeps_the_current_slot_that_came_before_its_ego_state(graph):
    """A restarted vehicle is handed the histories: its ego topic's ends at the step before the
    world's current one, its inputs' already holds the current slot (the world publishes a step's
    broadcasts before its ego states). The current slot is kept until the ego state comes. Before,
    it was refused as 'ahead', the step was never answered and the vehicle was killed as stalled
    (the extra rejected events of test_ros_faults' supervise tests)."""
    from platoon_ros.ros.runtime import StopFlag

    stop = StopFlag()
    c, publish_ego, publish_broadcast, commands = graph("lockstep")
    publish_broadcast(4)
    publish_ego(4)  # the newest ego state the world had sent this vehicle before it died
    publish_broadcast(5)  # the step the world is at, waiting for the vehicle to rejoin
    _ready(c)
    _until(lambda: c.take(c.ego_sub, 0) is False and c.ego is not None, "no ego state")
    assert c.ego[0] == 4
    _until(lambda: (c.take(c.input_subs[2], 2), c.complete.get(2, -1))[1] >= 4, "no slot 4")
    assert c.refused == {} and c.complete[2] == 4
    c.try_answer(stop)  # step 4: late, the world ignores it; then slot 5 is judged again, and used
    assert c.complete[2] == 5 and c.parked == {}
    publish_ego(5)
    _until(lambda: c.take(c.ego_sub, 0) is False and c.ego[0] == 5, "no ego state 5")
    c.try_answer(stop)
    assert commands(2) == [4, 5] and c.next_step == 6 and not c.refused


def test_a_realtime_copy_from_another_publisher_is_refused(graph):
    import rclpy
    from platoon_msgs.msg import VehicleState

    from platoon_ros.ros import qos
    from platoon_ros.ros.interface import position_topic
    from platoon_ros.ros.runtime import StopFlag

    stop = StopFlag()
    c, publish_ego, publish_broadcast, commands = graph("realtime")
    _answer_step_0(c, publish_ego, publish_broadcast, commands, stop)
    intruder = rclpy.create_node("intruder", context=c.node.context)
    try:
        forged = intruder.create_publisher(VehicleState, position_topic(2), qos.BROADCAST)
        _until(lambda: c.input_subs[2].get_publisher_count() == 2, "the intruder never matched")
        publish_broadcast(1, publisher=forged)  # the right slot and sender, the wrong publisher
        _until(lambda: c.take(c.input_subs[2], 2) is False and c.refused["foreign"] == 1, "not refused")
        assert c.complete[2] == 0 and c.receivers[2].held.position == 22.0
    finally:
        intruder.destroy_node()


# ----- a real graph: one vehicle process stopped and resumed during a realtime run -----------------


@pytest.mark.slow
def test_a_realtime_run_with_a_stalled_vehicle_holds_only_its_missed_steps(live):  # noqa: F811
    import os
    import signal
    from pathlib import Path

    import yaml

    from platoon_ros import bag

    dt, pauses = 0.1, (0.35, 0.5, 0.35)
    run = live(
        "stalled",
        str(CONFIG / "ring_povm.yaml"),
        "--set",
        "simulation.duration=8",
        "--set",
        f"simulation.dt={dt}",
        "--time-mode",
        "realtime",
        "--vehicles-per-process",
        "1",
    )
    run.wait_for(r"\[world\] t =")
    procs = {}
    for pid in run.children():
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if b"--vehicle-ids" in argv:
            procs[int(argv[argv.index(b"--vehicle-ids") + 1])] = pid
    assert len(procs) == 12
    slow = 5
    for pause in pauses:  # descheduled for several periods, three times
        os.kill(procs[slow], signal.SIGSTOP)
        time.sleep(pause)
        os.kill(procs[slow], signal.SIGCONT)
        time.sleep(0.6)
    code, _ = run.finish()
    assert code == 0, run.stderr()
    rec = bag.read_run(run.out)
    assert len(rec.step) == 81
    held = [e["vehicle_id"] for e in rec.events if e["kind"] == "command_held"]
    ahead = [e for e in rec.events if e["kind"] == "rejected" and ": ahead (" in e["detail"]]
    assert ahead == []  # before: a vehicle one step behind refused every next slot (a cascade)
    custom = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert int(custom["held_commands"]) == len(held)
    others = max(held.count(i) for i in range(1, 13) if i != slow)  # what the machine's load alone cost
    missed = sum(round(p / dt) + 2 for p in pauses)  # the periods it was stopped, and one either side
    assert 1 <= held.count(slow) <= missed + others, held
