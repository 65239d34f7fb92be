"""The world survives anything on its domain (docs/design/world-intake.md).

Each test starts a real lockstep run (``platoon run --backend ros``, the ``live`` fixture of
test_ros_runtime.py, on a domain the launcher leases) and attacks it from a separate rclpy
process (adversary_world.py) once the run is at a given step, or runs real vehicle processes
whose messages are poisoned (poison_site/sitecustomize.py). A refused input must leave the run
equal, bit for bit, to its twin ``engine.simulate(load_scenario(file, overrides))``, be
recorded on ``/world/events`` with a short detail naming the sender, and give the exit status
that says so (3: faults were seen).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG
from test_ros_runtime import live  # noqa: F401  (the fixture)

from platoon_ros import bag, engine
from platoon_ros.model.faults import FAULT, REACTION, FaultPlan
from platoon_ros.model.spec import Disturbance
from platoon_ros.ros import wire
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_povm.yaml"
HERE = Path(__file__).resolve().parent
ADVERSARY = HERE / "adversary_world.py"
POISON_SITE = HERE / "poison_site"
SMALL = ["vehicles.count=4", "road.length=88"]
INFO = 4
# every event the world writes is a line; the longest of its own (a foreign sender's node and gid) is < 200
MAX_DETAIL = 200


def sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def attack(run, at_step: int, *attacks: str) -> dict:
    """Run the adversary on the run's domain until it is done; its JSON report."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(run.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.Popen(
        [sys.executable, str(ADVERSARY), "--at-step", str(at_step), *attacks],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["matched"], report  # every attacked topic had the world's subscription
    return report


def assert_equals(rec, ref) -> None:
    """Bit for bit: the states of every step, as the bag holds them, are the reference's."""
    assert rec.complete and list(rec.step) == list(range(ref.position.shape[0]))
    for name in ("position", "velocity", "acceleration"):
        assert np.array_equal(getattr(rec, name), getattr(ref, name)[:, 0]), name


def finished(run, timeout: float = 180) -> tuple[int, str, bag.RecordedRun]:
    code, stdout = run.finish(timeout=timeout)
    rec = bag.read_run(run.out)
    for e in rec.events:
        assert len(e["detail"]) <= MAX_DETAIL, e
    return code, stdout, rec


def test_malformed_bytes_and_poison_on_every_input_are_refused_and_the_run_equals_its_twin(live):  # noqa: F811
    overrides = [*SMALL, "simulation.duration=30"]
    run = live("poison", str(RING), *sets(overrides), "--wait-observers", "1")
    report = attack(
        run,
        50,
        "events-raw",
        "events-poison",
        "events-alien",
        "cmd-raw",
        "cmd-poison",
        "disturb-raw",
        "disturb-deep",
        "disturb-laughs",
        "disturb-huge",
    )
    code, stdout, rec = finished(run)
    assert 50 <= report["attacked_at"] < 300  # mid-run
    assert code == 3, run.stderr()
    assert_equals(rec, engine.simulate(load_scenario(RING, overrides)))
    gid = report["gid"]
    by_gid = {g: [e for e in rec.events if g in e["detail"]] for g in gid.values()}
    # every input refused, each sender named by its gid and node, at or after the attack's step
    for name in ("events-raw", "events-poison", "events-alien"):
        (e,) = by_gid[gid[name]]
        assert (e["kind"], e["category"], e["vehicle_id"]) == ("foreign_event", FAULT, 0)
        assert "/adversary" in e["detail"] and e["step"] >= 50
    # one foreign_command per foreign publisher, however many commands it sent
    for name in ("cmd-raw", "cmd-poison"):
        (e,) = by_gid[gid[name]]
        assert (e["kind"], e["category"], e["vehicle_id"]) == ("foreign_command", FAULT, 2)
    reasons = {
        "disturb-raw": "request: text of 4294967280 bytes (at most 4096)",
        "disturb-deep": "request: 40012 bytes, over the limit of 4112",
        "disturb-laughs": "disturbance: more than 64 values once its aliases are expanded",
        "disturb-huge": "disturbance.set_velocity = 1e+308: must be a number in [-safety.max_speed, sa...",
    }
    for name, reason in reasons.items():
        got = by_gid[gid[name]]
        assert got and all((e["kind"], e["category"]) == ("disturbance_rejected", INFO) for e in got)
        assert got[0]["detail"].endswith(reason), got[0]["detail"]
    # nothing of the poison went out as it came: no vehicle 99, no 100 kB detail, no step 10**15
    assert all(e["vehicle_id"] <= 4 and e["step"] <= 300 for e in rec.events)
    assert Counter(e["kind"] for e in rec.events if e["category"] == FAULT) == {
        "foreign_event": 3,
        "foreign_command": 2,
    }
    assert "foreign_event x3" in stdout and "foreign_command x2" in stdout
    assert {m for _a, m in commands(run.out, 2).values()} == {"povm"}  # only vehicle 2's own


def commands(out: Path, vehicle: int) -> dict[int, tuple[float, str]]:
    got = {}
    for _t, data in bag.read_topic(out, f"/vehicle_{vehicle}/cmd"):
        _stamp, vid, step, a, mode = wire.decode_command(data)
        assert vid == vehicle
        got[step] = (a, mode)
    return got


def test_a_flood_on_the_world_inputs_is_reported_and_neither_stalls_nor_evicts_the_vehicles(live):  # noqa: F811
    """A sender publishing as fast as it can on /vehicles/events and on vehicle 2's cmd topic
    (the topic vehicle 2 itself answers on) until the run ends: every step still gets every
    vehicle's own command, the run equals its twin, and each flood is one ``flood`` fault per
    second and sender at most."""
    overrides = [*SMALL, "simulation.duration=40"]
    # a step under the flood is slow (the world's DDS threads share 2 cores with the flood, not its
    # own intake, which is bounded): a long step timeout tells a slow step from a lost command
    run = live("flood", str(RING), *sets(overrides), "--wait-observers", "1", "--step-timeout", "30")
    report = attack(run, 20, "flood-events", "flood-cmd")
    code, _stdout, rec = finished(run)
    assert code == 3, run.stderr()
    assert_equals(rec, engine.simulate(load_scenario(RING, overrides)))
    assert report["sent"]["flood-events"] >= 2000 and report["sent"]["flood-cmd"] >= 2000
    floods = [e for e in rec.events if e["kind"] == "flood"]
    for name, topic in (("flood-events", "/vehicles/events"), ("flood-cmd", "/vehicle_2/cmd")):
        mine = [e for e in floods if report["gid"][name] in e["detail"]]
        assert mine and all(e["category"] == FAULT and e["detail"].startswith(topic) for e in mine), floods
        assert len(mine) <= 12  # once per 1 s window, over a run of a few seconds
        assert all(e["value"] >= 1 for e in mine)  # the count of dropped messages
    kinds = Counter(e["kind"] for e in rec.events if e["category"] == FAULT)
    assert set(kinds) == {"flood", "foreign_event", "foreign_command"}, kinds  # no vehicle timed out
    assert sorted(commands(run.out, 2)) == list(range(401))


def poisoned_env(monkeypatch, commands: str = "", events: str = "") -> None:
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(POISON_SITE), os.environ.get("PYTHONPATH", "")]))
    if commands:
        monkeypatch.setenv("PLATOON_TEST_POISON", commands)
    if events:
        monkeypatch.setenv("PLATOON_TEST_POISON_EVENT", events)


def test_a_nan_absurd_or_malformed_command_of_a_vehicle_is_never_integrated(live, monkeypatch):  # noqa: F811
    """Real vehicle processes send, for one step each: NaN (vehicle 2, step 40), 1e6 m/s^2 and
    -inf (vehicle 3, steps 60 and 61; the limit is safety.max_speed / dt = 600 m/s^2), a
    command cut to 30 bytes (vehicle 4, step 50) and one naming vehicle 2 (vehicle 1, step 70).
    Each is refused as if it were missing, so 'hold' answers for that one step. The twin is
    the engine with each hold as a one-step acceleration disturbance, computed by the engine."""
    poisoned = [
        (2, 40, "nan", "invalid_command"),
        (4, 50, "truncate", "malformed_command"),
        (3, 60, "1e6", "invalid_command"),
        (3, 61, "-inf", "invalid_command"),
        (1, 70, "vehicle", "malformed_command"),
    ]
    poisoned_env(monkeypatch, commands=",".join(f"{v}:{j}:{x}" for v, j, x, _k in poisoned))
    overrides = [*SMALL, "simulation.duration=10"]
    run = live("nan", str(RING), *sets(overrides))
    code, stdout, rec = finished(run)
    assert code == 3, run.stderr()
    held: list[dict] = []
    for vid, step, _x, _k in poisoned:  # hold: the acceleration applied at the step before
        ref = engine.simulate(load_scenario(RING, [*overrides, f"disturbances={json.dumps(held)}"]))
        held.append(
            {
                "time": step * 0.1,
                "vehicle": vid,
                "duration": 0.1,
                "acceleration": float(ref.acceleration[step - 1, 0, vid - 1]),
            }
        )
    twin = engine.simulate(load_scenario(RING, [*overrides, f"disturbances={json.dumps(held)}"]))
    assert not np.array_equal(twin.position, engine.simulate(load_scenario(RING, overrides)).position)
    assert_equals(rec, twin)
    faults = [(e["vehicle_id"], e["step"], e["kind"]) for e in rec.events if e["category"] == FAULT]
    assert faults == [(v, j, k) for v, j, _x, k in poisoned]
    values = [e["value"] for e in rec.events if e["kind"] == "invalid_command"]
    assert math.isnan(values[0]) and values[1:] == [1e6, -math.inf]
    details = [e["detail"] for e in rec.events if e["kind"] == "malformed_command"]
    assert details[0].startswith("/vehicle_4/cmd from /vehicle_4, gid ")
    assert details[0].endswith(": command: truncated at byte 28")  # its step is at 28..36
    assert details[1].endswith(": command: vehicle_id 2, step 70 (the world is at step 70)")
    replaced = [(e["vehicle_id"], e["step"], e["value"]) for e in rec.events if e["category"] == REACTION]
    assert replaced == [(v, j, h["acceleration"]) for (v, j, _x, _k), h in zip(poisoned, held)]
    assert "reactions: command_replaced x5" in stdout
    assert "dead vehicle(s)" not in stdout  # not marked dead: each answers the next step again
    assert sorted(commands(run.out, 2)) == [j for j in range(101) if j != 40]  # a refused command is not recorded


def test_vehicle_events_with_absurd_fields_are_refused_not_republished(live, monkeypatch):  # noqa: F811
    """Under a leader outage every follower reports 'degraded' then 'recovered'. Vehicle 1's
    'degraded' has a 2000-character detail, vehicle 2's claims to be vehicle 3's, vehicle 3's
    says step 10**12: each is refused (malformed_event), their 'recovered' are republished."""
    poisoned_env(monkeypatch, events="1:degraded:detail,2:degraded:vehicle,3:degraded:step")
    overrides = [*SMALL, "simulation.duration=5", "faults=[{kind: outage, time: 1.0, duration: 2.0}]"]
    run = live("events", str(RING), *sets(overrides))
    code, stdout, rec = finished(run)
    assert code == 3, run.stderr()
    assert_equals(rec, engine.simulate(load_scenario(RING, overrides)))
    fp = FaultPlan.from_scenario(load_scenario(RING, overrides))
    first = int(np.flatnonzero(fp.degraded)[0])  # the step the followers degrade at
    bad = sorted((e["vehicle_id"], e["detail"].split(": ", 1)[1]) for e in rec.events if e["kind"] == "malformed_event")
    assert bad == [
        (1, "event: detail of 2001 bytes (at most 1024)"),
        (2, f"event degraded: vehicle_id 3, step {first} from vehicle 2's node"),
        (3, "event degraded: vehicle_id 3, step 1000000000000 from vehicle 3's node"),
    ]
    assert all(
        "/vehicle_" in e["detail"] and "gid " in e["detail"] for e in rec.events if e["kind"] == "malformed_event"
    )
    kinds = Counter((e["kind"], e["vehicle_id"]) for e in rec.events if e["category"] == REACTION)
    assert kinds == {("recovered", 1): 1, ("recovered", 2): 1, ("recovered", 3): 1}
    assert "faults: outage x1, malformed_event x3" in stdout


def test_a_nan_acceleration_in_realtime_mode_holds_the_last_command(live, monkeypatch):  # noqa: F811
    """Realtime: a refused command is a missing one, so the last command is held at the deadline."""
    poisoned_env(monkeypatch, commands="2:15:nan")
    overrides = [*SMALL, "simulation.duration=3", "simulation.time_mode=realtime"]
    run = live("nan_rt", str(RING), *sets(overrides))
    code, _stdout, rec = finished(run)
    assert code == 3, run.stderr()
    assert rec.acceleration[15, 1] == rec.acceleration[14, 1]
    held = [e for e in rec.events if e["kind"] == "command_held" and e["vehicle_id"] == 2]
    assert 15 in [e["step"] for e in held]
    assert [(e["step"], e["kind"]) for e in rec.events if e["category"] == FAULT] == [(15, "invalid_command")]
    assert np.isfinite(rec.position).all() and np.isfinite(rec.velocity).all()


# ----- the decoders and limits of platoon_ros.ros.intake, without a ROS graph -----------------------


def serialized(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


def a_command(frame: str = "", mode: str = "povm", vid: int = 2, step: int = 7, acc: float = -1.25):
    from platoon_msgs.msg import AccelerationCommand

    m = AccelerationCommand(vehicle_id=vid, step=step, acceleration=acc, mode=mode)
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 3, 500
    return serialized(m)


def an_event(
    detail: str = "vehicle 3 rejected vehicle 12's message: jump",
    kind: str = "rejected",
    category: int = 3,
    frame: str = "",
):
    from platoon_msgs.msg import WorldEvent

    m = WorldEvent(step=42, category=category, kind=kind, vehicle_id=3, value=12.0, detail=detail)
    m.header.frame_id = frame
    return serialized(m)


def test_intake_decodes_what_rclpy_serializes():
    from platoon_ros.ros import intake

    for frame, mode in (("", "povm"), ("more", "ovm"), ("x" * 64, "m" * 32), ("ab", "")):
        assert intake.command(a_command(frame, mode)) == (2, 7, -1.25)
    assert intake.command(a_command(acc=math.inf))[2] == math.inf  # decoded; the world judges it
    for detail, frame in (("", ""), ("é" * 512, "f"), ("d" * 1024, "")):
        assert intake.event(an_event(detail, frame=frame)) == (42, 3, "rejected", 3, 12.0, detail)
    from std_msgs.msg import String

    assert (
        intake.string(serialized(String(data="{time: 1, vehicle: 2, set_velocity: 3}")))
        == "{time: 1, vehicle: 2, set_velocity: 3}"
    )


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "command: not little-endian CDR (0 bytes)"),
        (b"\x00\x00\x00\x00" + bytes(60), "command: not little-endian CDR (64 bytes)"),  # big endian
        (
            b"\x00\x01\x00\x00" + b"\x00" * 8 + b"\xf0\xff\xff\xff" + bytes(40),
            "command: header.frame_id of 4294967280 bytes (at most 64)",
        ),
        (a_command()[:40], "command: truncated at byte 36"),  # the acceleration is at 36..44
        (a_command() + bytes(8), "command: 8 bytes after the message"),
        (a_command() + bytes(300), "command: 353 bytes, over the limit of 256"),
        (a_command("x" * 65), "command: header.frame_id of 66 bytes (at most 64)"),
        (a_command(mode="m" * 33), "command: mode of 34 bytes (at most 32)"),
        (an_event("d" * 1025), "event: detail of 1026 bytes (at most 1024)"),
        (an_event(kind="Bad Kind"), "event: kind 'Bad Kind' is not a lower-case name"),
        (an_event(category=9), "event: category 9 (known: 0..4)"),
        (an_event().replace(b"jump\x00", b"jump\xff"), "event: detail runs past the message or lacks its NUL"),
        (an_event().replace(b"rejected", b"reject\xff\xfe"), "event: kind is not UTF-8"),
    ],
)
def test_intake_refuses_malformed_bytes_with_one_line(data, reason):
    from platoon_ros.ros import intake

    decode = intake.event if reason.startswith("event") else intake.command
    with pytest.raises(intake.Malformed) as err:
        decode(data)
    assert str(err.value) == reason


def test_intake_decoders_are_total_on_every_prefix_and_on_random_damage():
    """Whatever the bytes, a decoder returns or raises Malformed: never another exception."""
    import random

    from platoon_ros.ros import intake

    rng = random.Random(13)
    for decode, good in (
        (intake.command, a_command()),
        (intake.command, a_command("more", "ovm")),
        (intake.event, an_event()),
        (intake.string, serialized(__import__("std_msgs.msg").msg.String(data="abc"))),
    ):
        samples = [good[:k] for k in range(len(good))]
        for _ in range(3000):
            b = bytearray(good)
            for _ in range(rng.randint(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            samples.append(bytes(b))
        samples += [bytes(rng.randrange(256) for _ in range(rng.randrange(80))) for _ in range(1000)]
        refused = 0
        for data in samples:
            try:
                got = decode(data)
            except intake.Malformed as err:
                refused += 1
                got = None
                assert "\n" not in str(err) and len(str(err)) <= 80
            if decode is intake.command:  # the one-unpack fast path agrees with the general reader
                try:
                    assert intake._command(data) == got
                except intake.Malformed:
                    assert got is None
        assert refused >= len(good)  # every proper prefix at least


def disturbance_scenario():
    return load_scenario(RING, [*SMALL, "simulation.duration=30"])


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("- " * 2000 + "x", "disturbance: nested deeper than 4 levels"),
        ("[" * 2000 + "]" * 2000, "disturbance: nested deeper than 4 levels"),
        ("x" * 5000, "disturbance: 5000 characters, over the limit of 4096"),
        (
            (
                "{time: 3, vehicle: 2, set_velocity: [&a [l,l,l,l,l,l,l,l,l], &b [*a,*a,*a,*a,*a,*a,*a,*a,*a], "
                "&c [*b,*b,*b,*b,*b,*b,*b,*b,*b]]}"
            ),
            "disturbance: more than 64 values once its aliases are expanded",
        ),
        (
            "{time: 3, vehicle: 2, set_velocity: 1e308}",
            "disturbance.set_velocity = 1e+308: must be a number in [-safety.max_speed, safety.max_speed] = [-60, 60] m/s",
        ),
        (
            "{time: 3, vehicle: 2, set_velocity: -60.5}",
            "disturbance.set_velocity = -60.5: must be a number in [-safety.max_speed, safety.max_speed] = [-60, 60] m/s",
        ),
        (
            "{time: 3, vehicle: 2, acceleration: 40, duration: 2}",
            "acceleration = 40 for 2 s: |a| * duration must be <= safety.max_speed = 60 m/s",
        ),
        (
            "{time: 3, vehicle: 2, acceleration: -1, duration: 1e300}",
            "duration = 1e+300: must be <= simulation.duration",
        ),
        ("{time: 1.0, vehicle: 2, set_velocity: 3}", "time = 1.0: already past (the world is at t = 2 s)"),
        (
            "{time: 3, vehicle: 2, set_velocity: " + "9" * 400 + "}",
            "disturbance: an integer of more than 64 characters at line 1",
        ),
        ("{time: 3, vehicle: 5, set_velocity: 3}", "disturbance.vehicle = 5: must be a vehicle id in 1..4"),
        (
            "{time: 3, vehicle: 2, set_velocity: 3, x: 1}",
            "disturbance.x: unknown key (known: acceleration, duration, set_velocity, time, vehicle)",
        ),
        (
            "{time: 3, vehicle: 2, set_velocity: .nan}",
            "disturbance.set_velocity = nan: must be a number in [-safety.max_speed, safety.max_speed] = [-60, 60] m/s",
        ),
    ],
)
def test_intake_refuses_bad_disturbances_with_one_line(text, reason):
    from platoon_ros.ros import intake

    with pytest.raises(intake.InputError) as err:
        intake.disturbance(text, disturbance_scenario(), 20)
    assert str(err.value) == reason


def test_intake_accepts_a_bounded_disturbance_and_the_acceleration_limit_is_max_speed_per_step():
    from platoon_ros.ros import intake

    s = disturbance_scenario()
    assert intake.disturbance("{time: 2.0, vehicle: 2, set_velocity: -60}", s, 20) == Disturbance(
        time=2.0, vehicle=2, set_velocity=-60
    )
    assert intake.disturbance("{time: 3, vehicle: 4, acceleration: -30, duration: 2}", s, 20).duration == 2
    assert intake.max_acceleration(s) == 60.0 / 0.1


def test_budget_by_hand():
    """burst 3, 1 token per step, 2 per second: spends and refusals computed by hand."""
    from platoon_ros.ros.intake import Budget

    b = Budget(per_step=1, per_second=2, burst=3, window_s=1.0, max_senders=2)
    ok, refused, report = Budget.OK, Budget.REFUSED, Budget.REPORT
    assert [b.spend(b"a", 0, 10.0) for _ in range(5)] == [ok, ok, ok, report, refused]
    assert b.spend(b"a", 2, 10.0) == ok and b.spend(b"a", 2, 10.0) == ok  # 2 steps: 2 tokens
    assert b.spend(b"a", 2, 10.0) == refused  # still within the report window
    assert b.spend(b"a", 2, 10.25) == refused  # 0.25 s: half a token
    assert b.spend(b"a", 2, 10.5) == ok  # 0.5 s in all: one token
    assert b.spend(b"a", 2, 11.0) == ok and b.spend(b"a", 2, 11.0) == report  # a new window: reported again
    assert b.refused(b"a") == 5
    assert b.spend(b"a", 100, 99.0) == ok  # refilled, but never past the burst
    assert [b.spend(b"a", 100, 99.0) for _ in range(3)] == [ok, ok, report]
    # beyond max_senders, new senders share one bucket
    assert b.spend(b"b", 0, 10.0) == ok
    assert [b.spend(s, 0, 10.0) for s in (b"c", b"d", b"e", b"f")] == [ok, ok, ok, report]
    assert b.refused(b"zzz") == 1
    # a known sender (reserved) has a full bucket of its own, however many others there are
    for k in range(3):
        b.reserve(b"vehicle %d" % k)
    assert [b.spend(b"vehicle 2", 0, 10.0) for _ in range(4)] == [ok, ok, ok, report]
    assert b.spend(b"vehicle 0", 0, 10.0) == ok  # not drawn from the shared bucket, nor from vehicle 2's
    assert b.spend(b"g", 0, 10.0) == refused  # a new unknown sender still shares the spent one
    b.reserve(b"c")  # it shared the others' bucket: now a full one of its own
    assert [b.spend(b"c", 0, 10.0) for _ in range(4)] == [ok, ok, ok, report]
    b.reserve(b"a")  # tracked apart before: keeps its spent bucket (reported at 99.0 s)
    assert b.spend(b"a", 100, 99.0) == refused


def test_a_thousand_bound_vehicles_each_keep_their_own_command_budget():
    """At N = 1000 the world's cmd budget tracked 256 senders; the rest shared one bucket of 200
    commands, so 744 honest vehicles were dropped as a flood within a step (seen: 930 step
    timeouts). Every bound vehicle's publisher has its own bucket: 1000 of them send a burst of
    200 each and none is refused; an unknown 1001st sender still is, past its shared burst."""
    from platoon_ros.ros.intake import Budget

    b = Budget(per_step=4, per_second=50, burst=200)
    vehicles = [b"gid-%04d" % i for i in range(1000)]
    for key in vehicles:
        b.reserve(key)
    assert all(b.spend(key, 1, 5.0) == Budget.OK for _ in range(200) for key in vehicles)
    assert all(b.spend(key, 1, 5.0) == Budget.REPORT for key in vehicles)  # each over its own, once
    rogues = [b"rogue-%04d" % i for i in range(300)]  # 256 tracked apart, 44 share one bucket
    assert [b.spend(r, 1, 5.0) for r in rogues].count(Budget.OK) == 300
    assert [b.spend(b"rogue-late", 1, 5.0) for _ in range(200)].count(Budget.OK) == 200 - 44


def test_a_sender_discovery_has_not_named_is_an_unknown_node_in_the_event():
    # rmw names an endpoint's node "_NODE_NAMESPACE_UNKNOWN_"/"_NODE_NAME_UNKNOWN_" until discovery
    # gives it; an event then says "unknown node" (a flood's detail was 216 characters with them)
    from types import SimpleNamespace

    from platoon_ros.ros.world.intake import _describe

    gid = bytes(range(16))
    placeholder = SimpleNamespace(node_namespace="_NODE_NAMESPACE_UNKNOWN_", node_name="_NODE_NAME_UNKNOWN_")
    assert _describe(placeholder, gid) == f"unknown node, gid {gid.hex()}"
    assert _describe(None, gid) == f"unknown node, gid {gid.hex()}"
    named = SimpleNamespace(node_namespace="/p1", node_name="rogue")
    assert _describe(named, gid) == f"/p1/rogue, gid {gid.hex()}"
