"""A vehicle node survives anything on its input topics (docs/design/network-input.md).

The live cases start a real lockstep run (``platoon run --backend ros``, N = 4, 3 s) that
waits for one observer (``--wait-observers 1``); ``test/adversary.py`` runs as a separate rclpy
process on the run's domain, matches the vehicles' readers first, then becomes that observer
and publishes its poison on every step. Each run must equal its twin, the in-process engine's
run of the same scenario, bit for bit, and record every refusal in the bag's /world/events.
The other cases drive one vehicle's intake in-process with bytes from the world's own gid.
"""

from __future__ import annotations

import math
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CONFIG
from hypothesis import given, settings
from hypothesis import strategies as st
from test_ros_runtime import live  # noqa: F401  (the fixture)

from platoon_ros import bag, cdr, engine
from platoon_ros.model.faults import FAULT, REACTION, slot_limit, slot_rejection
from platoon_ros.ros import vehicle_intake as intake
from platoon_ros.ros import wire
from platoon_ros.ros.runtime import die_with_parent
from platoon_ros.scenario import load_scenario

ADVERSARY = Path(__file__).resolve().parent / "adversary.py"
SCENARIO = CONFIG / "ring_povm.yaml"
OVERRIDES = ["simulation.duration=3", "vehicles.count=4", "road.length=88"]
STEPS = 30
LEADER = "/vehicle_4/position"  # P-OVM: followers 1, 2, 3 listen to the leader


def twin_equal(out: Path) -> bag.RecordedRun:
    rec = bag.read_run(out)
    r = engine.simulate(load_scenario(SCENARIO, OVERRIDES))
    assert rec.complete and list(rec.step) == list(range(STEPS + 1))
    assert np.array_equal(rec.position, r.position[:, 0]) and np.array_equal(rec.velocity, r.velocity[:, 0])
    return rec


def attack(run, attack: str, topic: str, listeners: int, *extra: str, timeout: float = 120):
    """(exit status, stdout, adversary gid hex, copies sent) of a live run (``--wait-observers 1``)
    that test/adversary.py attacks on ``topic`` once ``listeners`` vehicle readers matched it; the
    adversary is stopped by pid, on failure too."""
    from platoon_ros.ros import domain

    domain_id = int(run.wait_for(r"ROS_DOMAIN_ID=(\d+)").group(1))  # the run holds this domain's lease
    adv = subprocess.Popen(
        [sys.executable, str(ADVERSARY), attack, topic, str(listeners), *extra],
        env=domain.ros_environment(domain_id),  # the launcher's: loopback, its transport
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: die_with_parent(signal.SIGKILL),  # no orphan publishing on a domain freed
    )
    try:
        ready = adv.stdout.readline().split()
        assert ready and ready[0] == "ready", run.stderr()
        code, stdout = run.finish(timeout=timeout)
        out, _ = adv.communicate(timeout=60)
    finally:
        if adv.poll() is None:
            adv.kill()
            adv.wait(timeout=10)
    sent = int(out.split()[-1])
    assert sent > 0
    return code, stdout, ready[1], sent


def attacked_run(live, name: str, attack_kind: str, topic: str, listeners: int, *extra: str):  # noqa: F811
    """(exit status, stdout, adversary gid hex, copies sent, recorded run) of a run under attack."""
    sets = [a for o in OVERRIDES for a in ("--set", o)]
    run = live(name, str(SCENARIO), *sets, "--wait-observers", "1", "--step-timeout", "10")
    code, stdout, gid, sent = attack(run, attack_kind, topic, listeners, "--steps", str(STEPS), *extra)
    return code, stdout, gid, sent, twin_equal(run.out)


def assert_foreign_refused(rec, stdout: str, gid: str, topic: str, listeners: list[int]) -> None:
    foreign = [e for e in rec.events if e["kind"] == "foreign_broadcast"]
    assert sorted(e["vehicle_id"] for e in foreign) == listeners  # once per sender and vehicle
    for e in foreign:
        assert e["category"] == FAULT
        assert f"on {topic} from a publisher that is not the world's (/adversary, gid {gid})" in e["detail"]
    assert not [e for e in rec.events if e["kind"] == "rejected"]  # nothing of it reached a Receiver
    assert f"foreign_broadcast x{len(listeners)}" in stdout


def test_malformed_bytes_on_the_leader_topic_are_refused_and_the_run_equals_its_twin(live):  # noqa: F811
    code, stdout, gid, _sent, rec = attacked_run(live, "malformed", "malformed", LEADER, 3)
    assert code == 3, stdout
    assert_foreign_refused(rec, stdout, gid, LEADER, [1, 2, 3])
    assert (
        "bytes that are not a VehicleState" in next(e for e in rec.events if e["kind"] == "foreign_broadcast")["detail"]
    )


def test_a_forged_broadcast_1000_steps_ahead_is_refused_and_the_run_equals_its_twin(live):  # noqa: F811
    code, stdout, gid, _sent, rec = attacked_run(live, "ahead", "ahead", LEADER, 3)
    assert code == 3, stdout
    assert_foreign_refused(rec, stdout, gid, LEADER, [1, 2, 3])
    assert all(
        "its first: vehicle_id 4, step 1000, stamp 100 s" in e["detail"]
        for e in rec.events
        if e["kind"] == "foreign_broadcast"
    )  # delivered: its copy is described
    assert not [e for e in rec.events if e["kind"] == "collision"]


@pytest.mark.slow
def test_typed_poison_on_an_ego_state_is_refused_and_the_run_equals_its_twin(live):  # noqa: F811
    code, stdout, gid, _sent, rec = attacked_run(live, "poison", "poison", "/vehicle_1/ego_state", 1)
    assert code == 3, stdout
    assert_foreign_refused(rec, stdout, gid, "/vehicle_1/ego_state", [1])


@pytest.mark.slow
def test_copies_for_the_next_slots_complete_nothing_and_the_run_equals_its_twin(live):  # noqa: F811
    code, stdout, gid, _sent, rec = attacked_run(live, "next", "next", LEADER, 3)
    assert code == 3, stdout
    assert_foreign_refused(rec, stdout, gid, LEADER, [1, 2, 3])
    assert all(
        "its first: vehicle_id 4, step 0, stamp 0 s, x nan" in e["detail"]
        for e in rec.events
        if e["kind"] == "foreign_broadcast"
    )


@pytest.mark.slow
def test_a_flood_is_rate_limited_and_reported_and_the_run_equals_its_twin(live):  # noqa: F811
    code, stdout, gid, sent, rec = attacked_run(live, "flood", "flood", LEADER, 3, "--seconds", "3")
    assert code == 3, stdout
    assert_foreign_refused(rec, stdout, gid, LEADER, [1, 2, 3])
    floods = [e for e in rec.events if e["kind"] == "flood"]
    assert floods and all(e["category"] == FAULT and f"gid {gid})" in e["detail"] for e in floods)
    # every copy over the rate is counted in a flood report: per vehicle at most what was sent
    for vid in (1, 2, 3):
        counted = sum(e["value"] for e in floods if e["vehicle_id"] == vid)
        assert 0 < counted <= sent
    assert not [e for e in rec.events if e["kind"] in ("step_timeout", "vehicle_dead")]


# ----- one vehicle's intake, in-process, with bytes from the world's own gid -----------------


@pytest.fixture
def controller():
    """Vehicle 1 of the 4-vehicle P-OVM ring, on a node of its own domain, with its inputs
    bound as if the world had published them."""
    import rclpy

    from platoon_ros.model.platoon import Platoon
    from platoon_ros.ros import domain
    from platoon_ros.ros.vehicle_node import VehicleController

    lease = domain.acquire()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    try:
        node = rclpy.create_node("vehicle_1", context=context)
        scenario = load_scenario(SCENARIO, OVERRIDES)
        c = VehicleController(node, Platoon.from_scenario(scenario), 1, scenario)
        c.world_prefix, c.world_gid = b"w" * 12, {0: b"w" * 16, 4: b"w" * 16}
        yield c
        node.destroy_node()
    finally:
        context.try_shutdown()
        lease.close()


def state(stamp_s, vid, x, v, step, frame=""):
    if frame:
        import adversary

        return adversary.vehicle_state(stamp_s, vid, x, v, step, frame)
    return wire.vehicle_state(int(round(stamp_s * 1e9)), vid, x, v, 0.0, 0.0, step)


def test_refused_copies_from_the_world_gid_change_nothing(controller):
    c = controller
    c.on_ego(state(0.0, 1, 0.0, 10.0, 0))
    c.on_input(4, state(0.0, 4, 66.0, 10.0, 0))
    held, complete = c.receivers[4].held, dict(c.complete)
    assert held.position == 66.0 and complete == {4: 0}
    bad = [
        b"\x00\x01\x00\x00\x01\x02\x03",
        b"",
        state(0.1, 4, 67.0, 10.0, 1)[:50],  # malformed
        state(0.1, 3, 67.0, 10.0, 1),  # names another vehicle
        state(100.0, 4, 1066.0, 10.0, 1000),  # ahead of the slot limit
        state(0.1, 4, math.nan, 10.0, 2**63),
        state(0.0, 4, 66.0, 10.0, 2**64 - 1),
    ]
    for data in bad:
        c.on_input(4, data)
    assert c.receivers[4].held is held and c.complete == complete
    assert c.refused == {"malformed": 3, "wrong_vehicle": 1, "ahead": 3}
    # slot 1 before step 0 is answered: one past the limit, kept aside (judged once the limit moves)
    one_ahead = state(0.1, 4, 67.0, 10.0, 1)
    c.on_input(4, one_ahead)
    assert c.receivers[4].held is held and c.complete == complete and c.parked == {4: [one_ahead]}
    assert c.refused["ahead"] == 3
    for data in (
        b"\x01",
        state(0.1, 2, 0.0, 10.0, 1),
        state(0.1, 1, 0.0, 10.0, STEPS + 1),
        state(0.1, 1, math.inf, 10.0, 1),
    ):
        c.on_ego(data)
    assert c.ego == (0, 0.0, 10.0, 0.0)  # (step, position, velocity, applied acceleration)
    assert c.refused["beyond_run"] == 1 and c.refused["not_finite"] == 1
    c.tick(final=True)
    assert c.reported == {"rejected": 11}  # each refusal reported (under the burst), none as foreign


def test_content_rejections_complete_their_slot_but_never_move_the_held_message(controller):
    c = controller
    c.on_ego(state(0.0, 1, 0.0, 10.0, 0))
    c.on_input(4, state(0.0, 4, 66.0, 10.0, 0))
    c.next_step = 1  # step 0 answered: slot 1 may come
    c.on_input(4, state(0.1, 4, math.nan, 10.0, 1))  # the channel's corrupt fault: slot 1 delivered, rejected
    assert c.receivers[4].held.position == 66.0 and c.complete == {4: 1}
    c.next_step = 2
    c.on_input(4, state(0.2, 4, 68.0, 10.0, 2, frame="more"))  # a copy the slot's last one follows
    assert c.receivers[4].held.position == 68.0 and c.complete == {4: 1}
    c.tick(final=True)
    assert c.reported == {"rejected": 1}


def test_foreign_copies_are_refused_before_decoding_and_counted(controller, monkeypatch):
    c = controller
    # All copies arrive at one instant: the intake's clock stands still, so the bucket cannot
    # refill however slowly this loop runs (each admitted copy asks the graph for its name).
    # The refill at RATE is checked on its own in test_token_bucket_admits_the_burst_then_the_rate.
    monkeypatch.setattr(intake, "time", SimpleNamespace(monotonic=lambda: 1000.0))
    for _ in range(int(intake.BURST) * 3):
        c.foreign(4, b"x" * 16, b"\x00\x01\x00\x00\x01\x02\x03")
    s = c.book.senders[b"x" * 16]
    assert s.refused == intake.BURST * 3 and c.refused["foreign"] == intake.BURST * 3
    assert s.flooded == 2 * intake.BURST  # the burst, then nothing
    assert s.first.startswith("7 bytes that are not a VehicleState")
    c.tick(final=True)  # the name is unknown (no such endpoint): reported anyway, and the flood
    assert s.foreign_reported and s.flooded == 0
    assert c.reported == {"foreign_broadcast": 1, "flood": 1}


def test_a_flooding_foreign_sender_is_reported_once_the_world_can_take_the_report(controller, monkeypatch):
    """The ego and sensed topics are taken from the start, before the world has bound the
    vehicle's events (the SUMO sensed-poison run once lost its foreign_broadcast so): reports
    are held until the first ego state, then sent in the order made, the foreign one first."""
    import rclpy
    from platoon_msgs.msg import WorldEvent
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor

    from platoon_ros.ros import qos
    from platoon_ros.ros.interface import VEHICLE_EVENTS_TOPIC

    c = controller
    clock = [1000.0]
    monkeypatch.setattr(intake, "time", SimpleNamespace(monotonic=lambda: clock[0]))
    got: list[tuple[str, int]] = []
    observer = rclpy.create_node("world", context=c.node.context)
    observer.create_subscription(
        WorldEvent, VEHICLE_EVENTS_TOPIC, lambda m: got.append((m.kind, m.vehicle_id)), qos.STEP
    )
    executor = SingleThreadedExecutor(context=c.node.context)
    executor.add_node(observer)
    try:
        for _ in range(int(intake.BURST) * 3):  # on the ego topic, before any ego state
            c.foreign(0, b"x" * 16, b"\x00\x01\x00\x00\x01\x02\x03")
        clock[0] += intake.NAME_WAIT_S + 0.1  # past the name's wait and the flood's window
        c.tick()
        assert c.reported == {"foreign_broadcast": 1, "flood": 1}
        deadline = time.monotonic() + 20
        while c.event_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert c.event_pub.get_subscription_count() == 1
        # whatever the writer sent is acknowledged, so in the reader: nothing was sent
        assert c.event_pub.wait_for_all_acked(Duration(seconds=20))
        executor.spin_once(timeout_sec=0.0)
        assert got == []
        c.on_ego(state(0.0, 1, 0.0, 10.0, 0))
        while len(got) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert got == [("foreign_broadcast", 1), ("flood", 1)]
    finally:
        executor.shutdown(timeout_sec=1.0)
        observer.destroy_node()


# ----- the pieces, against hand computation ---------------------------------------------------


def test_slot_limit_is_the_next_step_or_the_ego_step_and_never_past_the_run():
    assert slot_limit(0, None, 30) == 0
    assert slot_limit(5, 4, 30) == 5  # lockstep: step 4 answered, slot 5 may come
    assert slot_limit(5, 5, 30) == 5  # step 5 not answered yet: slot 6 cannot have been sent
    assert slot_limit(0, 17, 30) == 17  # restarted: the ego state names the step the run is at
    assert slot_limit(40, 40, 30) == 30
    assert slot_rejection(6, 5) == "ahead" and slot_rejection(5, 5) is None


def test_token_bucket_admits_the_burst_then_the_rate():
    book = intake.SenderBook()
    s = book.get(b"g" * 16, "/t", 100.0)
    admitted = [book.admit(s, 100.0) for _ in range(int(intake.BURST) + 5)]
    assert admitted.count(True) == intake.BURST and s.flooded == 5
    later = 100.0 + 0.5  # half a second refills RATE / 2 tokens
    assert [book.admit(s, later) for _ in range(int(intake.RATE / 2) + 1)].count(True) == intake.RATE / 2
    assert book.due(100.0 + intake.WINDOW_S) == [(s, 6)] and s.flooded == 0
    assert book.due(100.0 + 2 * intake.WINDOW_S + 0.1) == []


def test_sender_bookkeeping_is_bounded():
    book = intake.SenderBook()
    for n in range(intake.MAX_SENDERS * 3):
        book.get(n.to_bytes(16, "big"), "/t", 0.0)
    assert len(book.senders) == intake.MAX_SENDERS + 1  # the rest pooled under b""


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200))
def test_read_vehicle_state_is_total_on_any_bytes(data):
    got = wire.read_vehicle_state(data)
    assert got is None or len(got) == 7


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.integers(0, 2**32 - 1),
    st.floats(),
    st.floats(),
    st.integers(0, 2**64 - 1),
    st.integers(0, 64),
)
def test_read_vehicle_state_reads_our_encoding_and_any_frame_id(sec, vid, x, v, step, flen):
    stamp = sec * 1_000_000_000 + 123
    data = wire.vehicle_state(stamp, vid, x, v, 0.5, -0.5, step)
    got = wire.read_vehicle_state(data)
    assert got[:2] == (stamp, vid) and got[4:6] == (0.5, -0.5) and got[6:] == (step, True)
    assert struct.pack("<dd", *got[2:4]) == struct.pack("<dd", x, v)  # bits, NaN included
    if flen > 1:
        import adversary

        framed = adversary.vehicle_state(sec + 123e-9, vid, 1.0, 2.0, step, "m" * (flen - 1))
        assert wire.read_vehicle_state(framed)[1:] == (vid, 1.0, 2.0, 0.0, 0.0, step, False)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=120))
def test_read_command_is_total_on_any_bytes(data):
    got = wire.read_command(data)
    assert got is None or len(got) == 5


def test_read_command_equals_decode_command_on_our_encoding():
    data = wire.acceleration_command(1_500_000_000, 3, 15, -0.25, b"povm")
    assert wire.read_command(data) == wire.decode_command(data) == (1_500_000_000, 3, 15, -0.25, "povm")
    assert wire.read_command(data[:-3]) is None


def test_an_event_about_absurd_values_still_encodes_within_its_fields():
    from platoon_ros.bag import _decode_event

    data = cdr.world_event(2**70, 2**70, REACTION, "k" * 500, -5, math.nan, "d\udcff" * 5000)
    e = _decode_event(data)
    assert e["step"] == 2**64 - 1 and e["vehicle_id"] == 0 and e["kind"] == "k" * cdr.MAX_KIND
    assert len(e["detail"]) == cdr.MAX_DETAIL and e["detail"].endswith("...") and math.isnan(e["value"])
    sec, _nsec = struct.unpack_from("<iI", data, 4)
    assert sec == 2**31 - 1
    assert _decode_event(cdr.world_event(1_000_000_000, 10, FAULT, "flood", 3, 7.0, "ok")) == {
        "step": 10,
        "category": FAULT,
        "kind": "flood",
        "vehicle_id": 3,
        "value": 7.0,
        "detail": "ok",
    }
