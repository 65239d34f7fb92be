"""The fault timeline, the receivers' validation, degradation and timeout policies (pure, no ROS)."""

import math

import numpy as np
import pytest
from conftest import CONFIG, PAPER

from platoon_ros.model import controllers
from platoon_ros.model import faults as F
from platoon_ros.model.channel import ChannelPlan, LinkImpairment
from platoon_ros.model.degradation import FallbackWatch
from platoon_ros.model.faults import (
    FaultPlan,
    Held,
    ReceiverLimits,
    newest_delivered,
    stamp_rejection,
    timeout_acceleration,
    validate_broadcast,
)
from platoon_ros.model.platoon import channel_plan
from platoon_ros.scenario import ScenarioError, load_scenario


def scenario(faults, *overrides, base=CONFIG / "ring_povm.yaml"):
    import yaml

    return load_scenario(base, [f"faults={yaml.safe_dump(faults, default_flow_style=True).strip()}", *overrides])


# --- schema --------------------------------------------------------------------------------

BAD_FAULTS = [
    ("{kind: kill_vehicle, time: 1.0, vehicle: 99}", "faults[0].vehicle = 99: must be a vehicle id in 1..12"),
    ("{kind: kill_vehicle, time: 1.0, vehicle: 0}", "faults[0].vehicle = 0"),
    ("{kind: kill_vehicle, time: 1.0, vehicle: 2.5}", "faults[0].vehicle = 2.5"),
    ("{kind: kill_vehicle, time: 1.0}", "faults[0].vehicle: missing"),
    ("{kind: explode, time: 1.0}", "faults[0].kind = 'explode': must be one of"),
    ("{time: 1.0, vehicle: 3}", "faults[0].kind: missing"),
    ("{kind: outage, time: 1.0}", "faults[0].duration: missing"),
    ("{kind: outage, time: 1.0, duration: -2}", "faults[0].duration = -2"),
    ("{kind: outage, time: 1.0, duration: .inf}", "faults[0].duration = inf"),
    ("{kind: outage, time: 100.0, duration: 1}", "faults[0].time = 100.0: must be a number in [0, "),
    ("{kind: outage, time: -1, duration: 1}", "faults[0].time = -1"),
    ("{kind: outage, time: '1', duration: 1}", "faults[0].time = '1'"),
    ("{kind: outage, duration: 1}", "faults[0].time: missing"),
    ("{kind: drop, time: 1, vehicle: 3, probability: 0}", "faults[0].probability = 0"),
    ("{kind: drop, time: 1, vehicle: 3, probability: 1.5}", "faults[0].probability = 1.5"),
    ("{kind: drop, time: 1, vehicle: 3, offset: 1}", "faults[0].offset: unknown key for kind drop"),
    ("{kind: corrupt, time: 1, vehicle: 3}", "faults[0].value: missing"),
    ("{kind: corrupt, time: 1, vehicle: 3, value: garbage}", "faults[0].value = 'garbage'"),
    ("{kind: corrupt, time: 1, vehicle: 3, value: jump, field: velocity}", "faults[0].field = 'velocity'"),
    ("{kind: corrupt, time: 1, vehicle: 3, value: nan, field: header}", "faults[0].field = 'header'"),
    ("{kind: corrupt, time: 1, vehicle: 3, value: jump, magnitude: -5}", "faults[0].magnitude = -5"),
    ("{kind: corrupt, time: 1, vehicle: 3, value: nan, magnitude: 5}", "faults[0].magnitude: not used"),
    ("{kind: clock_skew, time: 1, vehicle: 3}", "faults[0].offset: missing"),
    ("{kind: clock_skew, time: 1, vehicle: 3, offset: 0}", "faults[0].offset = 0"),
    ("{kind: clock_skew, time: 1, vehicle: 3, offset: .nan}", "faults[0].offset = nan"),
    ("[1, 2]", "faults[0] = [1, 2]: must be a mapping"),
]


@pytest.mark.parametrize("entry,message", BAD_FAULTS)
def test_bad_fault_entries_name_the_key(entry, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario(
            CONFIG / "ring_povm.yaml",
            [f"faults=[{{kind: outage, time: 1, duration: 1}}, {entry}]".replace("faults[0]", "faults[1]")],
        )
    text = str(err.value)
    assert message.replace("faults[0]", "faults[1]") in text
    assert "\n" not in text


def test_faults_must_be_a_list():
    with pytest.raises(ScenarioError, match=r"^faults = 'x': must be a list"):
        load_scenario(CONFIG / "ring_povm.yaml", ["faults=x"])


@pytest.mark.parametrize(
    "override,key",
    [
        ("safety.stale_after=0", "safety.stale_after"),
        ("safety.stale_after=0.01", "safety.stale_after"),  # below one step
        ("safety.max_speed=-1", "safety.max_speed"),
        ("safety.timeout_policy=panic", "safety.timeout_policy"),
        ("safety.brake_deceleration=0", "safety.brake_deceleration"),
        ("safety.future_tolerance=-1", "safety.future_tolerance"),
        ("safety.brake_deceleration=abc", "safety.brake_deceleration"),
        ("safety.nope=1", "safety.nope"),
    ],
)
def test_bad_safety_values_name_the_key(override, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario(CONFIG / "ring_povm.yaml", [override])
    assert str(err.value).startswith(key)


def test_defaults_are_filled_in():
    s = scenario(
        [
            {"kind": "outage", "time": 10.0, "duration": 2.0},
            {"kind": "drop", "time": 1.0, "vehicle": 3},
            {"kind": "corrupt", "time": 1.0, "vehicle": 3, "value": "jump"},
            {"kind": "corrupt", "time": 1.0, "vehicle": 3, "value": "past_stamp"},
            {"kind": "clock_skew", "time": 1.0, "vehicle": 3, "offset": -0.5},
        ]
    )
    outage, drop, jump, past, skew = s.faults
    assert outage.vehicle == 12  # the leader by default
    assert drop.to_dict() == {"kind": "drop", "time": 1.0, "vehicle": 3, "duration": 0.1, "probability": 1.0}
    assert jump.magnitude == 1000.0 and jump.field == "position"
    assert past.magnitude == 10.0
    assert skew.duration is None  # until the end of the run
    assert s.to_dict()["safety"] == F.SAFETY_DEFAULTS
    # the resolved scenario resolves to itself (it is what the bag stores)
    from platoon_ros.scenario import resolve

    assert resolve(s.to_dict()) == s


# --- receiver validation -------------------------------------------------------------------

LIM = ReceiverLimits(max_age=1.0, max_speed=60.0, future_tolerance=0.0, period=0.1)


@pytest.mark.parametrize(
    "stamp,position,velocity,held,reason",
    [
        (1.0, 10.0, 5.0, Held(0.9, 9.5), None),
        (1.0, math.nan, 5.0, Held(0.9, 9.5), "not_finite"),
        (1.0, 10.0, math.inf, Held(0.9, 9.5), "not_finite"),
        (1.0, -math.inf, 5.0, None, "not_finite"),
        (math.nan, 10.0, 5.0, None, "not_finite"),
        (1.2, 10.0, 5.0, Held(0.9, 9.5), "future"),  # now is 1.0
        (0.8, 10.0, 5.0, Held(0.9, 9.5), "out_of_order"),
        (0.9, 9.5, 5.0, Held(0.9, 9.5), None),  # a republished copy of the held message
        (-0.5, 10.0, 5.0, None, "stale"),  # 1.5 s old, limit 1.0 s
        (1.0, 10.0, 61.0, Held(0.9, 9.5), "speed"),
        (1.0, 1009.5, 5.0, Held(0.9, 9.5), "jump"),  # +1 km in 0.1 s
        (1.0, 9.5 + 60.0 * 0.2, 5.0, Held(0.9, 9.5), None),  # exactly max_speed * (dt + period)
        (1.0, 9.5 + 60.0 * 0.2 + 0.01, 5.0, Held(0.9, 9.5), "jump"),
    ],
)
def test_validate_broadcast(stamp, position, velocity, held, reason):
    assert validate_broadcast(1.0, stamp, position, velocity, held, LIM) == reason


def test_future_tolerance_and_stale_boundary():
    lim = ReceiverLimits(1.0, 60.0, 0.3, 0.1)
    assert stamp_rejection(1.0, 1.3, None, lim) is None
    assert stamp_rejection(1.0, 1.31, None, lim) == "future"
    assert stamp_rejection(2.0, 1.0, None, lim) is None  # exactly max_age old
    assert stamp_rejection(2.0, 0.99, None, lim) == "stale"
    assert stamp_rejection(2.0, 0.5, 0.5, lim) is None  # held copy again: not judged again


# --- timeout policies ----------------------------------------------------------------------


def test_timeout_policies():
    assert timeout_acceleration("hold", 0.7, 10.0, 3.0, 0.1) == 0.7
    assert timeout_acceleration("hold", None, 10.0, 3.0, 0.1) == 0.0
    assert timeout_acceleration("brake", 0.7, 10.0, 3.0, 0.1) == -3.0
    assert timeout_acceleration("brake", 0.7, 0.2, 3.0, 0.1) == pytest.approx(-2.0)  # stops, never reverses
    assert timeout_acceleration("brake", 0.7, 0.0, 3.0, 0.1) == 0.0
    v = np.array([10.0, 0.1, 0.0])
    assert np.allclose(timeout_acceleration("brake", None, v, 3.0, 0.1), [-3.0, -1.0, 0.0])
    with pytest.raises(ValueError):
        timeout_acceleration("panic", 0.0, 1.0, 3.0, 0.1)


# --- the plan ------------------------------------------------------------------------------


def test_no_faults_leave_the_channel_as_it_is():
    s = load_scenario(
        PAPER / "sim1_1_povm_a0p8.yaml",
        ["network.leader.jitter=0.3", "network.leader.loss=0.2", "network.leader.delay=0.2"],
    )
    base = channel_plan(s)
    fp = FaultPlan.from_scenario(s, base)
    assert np.array_equal(fp.channel.source, base.source)
    assert not fp.changes_channel and not fp.rejections
    # the fault layer's delivery rule is the channel's, and both are the independent oracle's
    from test_channel_oracle import oracle_source

    for k in range(1, 13):
        d = base.links[k].delay_steps(base.dt)
        assert np.array_equal(newest_delivered(base.arrival[k - 1], base.lost[k - 1], d), base.source[k - 1])
        assert base.source[k - 1].tolist() == oracle_source(base.steps, base.dt, base.links[k], s.network.seed, k)


def test_outage_holds_the_last_message_and_degrades_then_recovers():
    s = scenario([{"kind": "outage", "time": 10.0, "duration": 3.0}])
    fp = FaultPlan.from_scenario(s)
    src = fp.channel.source[11]
    assert list(src[98:102]) == [98, 99, 99, 99]
    assert np.all(src[100:130] == 99) and src[130] == 130
    assert np.array_equal(src[:100], np.arange(100)) and np.array_equal(src[130:], np.arange(130, 601))
    # stale after 1.0 s (no delay, no jitter): age 1.1 s at slot 110; fresh again at slot 130
    assert np.array_equal(np.flatnonzero(fp.degraded), np.arange(110, 130))
    ((kind, vid, value, detail),) = fp.events_at(100)
    assert (kind, vid, detail) == ("outage", 12, "outage on vehicle 12 for steps 100..129") and math.isnan(value)
    assert fp.channel.source[10, 100] == 100  # other senders untouched


def test_outage_under_a_delay_counts_age_beyond_the_delay():
    s = scenario([{"kind": "outage", "time": 10.0, "duration": 3.0}], "network.leader.delay=0.5")
    fp = FaultPlan.from_scenario(s)
    assert not fp.degraded[:100].any()  # a constant 0.5 s delay alone never counts as stale
    # last message 99 arrives at slot 104 and stays; stale once older than 0.5 + 1.0 s
    assert fp.channel.source[11, 130] == 99
    assert np.array_equal(np.flatnonzero(fp.degraded), np.arange(115, 135))


def test_drop_is_seeded_and_partial():
    faults = [{"kind": "drop", "time": 10.0, "duration": 20.0, "vehicle": 12, "probability": 0.5}]
    a, b = FaultPlan.from_scenario(scenario(faults)), FaultPlan.from_scenario(scenario(faults))
    assert np.array_equal(a.channel.source, b.channel.source)
    dropped = a.link.lost[11, 100:300].mean()
    assert 0.35 < dropped < 0.65
    assert not a.link.lost[11, :100].any() and not a.link.lost[11, 300:].any()
    c = FaultPlan.from_scenario(scenario(faults, "network.seed=2"))
    assert not np.array_equal(a.link.lost, c.link.lost)


def test_reorder_delivers_the_older_message_late_and_receivers_drop_it():
    fp = FaultPlan.from_scenario(scenario([{"kind": "reorder", "time": 30.0, "duration": 0.4, "vehicle": 12}]))
    src = fp.channel.source[11]
    assert list(src[299:305]) == [299, 299, 301, 301, 303, 304]
    copies = fp.copies(12, 301)
    assert [(c.step, c.extra) for c in copies] == [(301, None), (300, "reordered")]
    assert F.Rejection(301, 12, 300, "out_of_order") in fp.rejections
    assert F.Rejection(303, 12, 302, "out_of_order") in fp.rejections
    assert len(fp.rejections) == 2


def test_duplicates_change_nothing_a_receiver_holds():
    fp = FaultPlan.from_scenario(scenario([{"kind": "duplicate", "time": 5.0, "duration": 1.0, "vehicle": 11}]))
    assert [c.extra for c in fp.copies(11, 55)] == [None, "duplicate"]
    assert fp.copies(11, 60) == fp.copies(11, 60)[:1]
    assert np.array_equal(fp.channel.source, channel_plan(scenario([])).source)
    assert not fp.rejections


@pytest.mark.parametrize(
    "value,field,reason",
    [
        ("nan", "position", "not_finite"),
        ("inf", "velocity", "not_finite"),
        ("jump", "position", "jump"),
        ("future_stamp", "position", "future"),
        ("past_stamp", "position", "out_of_order"),
    ],
)
def test_corruption_is_rejected_and_the_previous_message_held(value, field, reason):
    fp = FaultPlan.from_scenario(
        scenario([{"kind": "corrupt", "time": 20.0, "vehicle": 12, "value": value, "field": field}])
    )
    assert fp.rejections == [F.Rejection(200, 12, 200, reason)]
    assert list(fp.channel.source[11, 199:202]) == [199, 199, 201]
    (c,) = fp.copies(12, 200)
    stamp, x, v = F.corrupt(c.corruption, c.stamp, 100.0, 10.0)
    # the world's corrupted copy fails the receivers' own check for exactly that reason
    assert validate_broadcast(20.0, stamp, x, v, Held(19.9, 99.0), fp.limits[12]) == reason


def test_corruption_under_a_delay_and_a_loss_is_held_every_time_it_is_republished():
    # the leader's message of step 200 is corrupt and every following message is lost for 0.5 s
    fp = FaultPlan.from_scenario(
        scenario(
            [
                {"kind": "corrupt", "time": 20.0, "vehicle": 12, "value": "nan"},
                {"kind": "outage", "time": 20.1, "duration": 0.5},
            ],
            "network.leader.delay=0.3",
        )
    )
    assert np.all(fp.channel.source[11, 203:209] == 199)
    assert [r.slot for r in fp.rejections] == list(range(203, 209))


def test_clock_skew_into_the_future_is_rejected_and_degrades():
    fp = FaultPlan.from_scenario(
        scenario([{"kind": "clock_skew", "time": 40.0, "vehicle": 12, "offset": 5.0, "duration": 2.0}])
    )
    src = fp.channel.source[11]
    assert np.all(src[400:420] == 399) and src[420] == 420
    assert {r.reason for r in fp.rejections} == {"future"}
    assert np.array_equal(np.flatnonzero(fp.degraded), np.arange(410, 420))


def test_clock_skew_into_the_past_makes_messages_out_of_order_until_they_catch_up():
    fp = FaultPlan.from_scenario(scenario([{"kind": "clock_skew", "time": 40.0, "vehicle": 12, "offset": -0.3}]))
    src = fp.channel.source[11]
    # stamps of steps 400, 401 (39.7, 39.8 s) are older than the held 399's (39.9 s); step 402's
    # equals it, and an equal stamp replaces the held copy (as the pre-start copies do)
    assert list(src[399:405]) == [399, 399, 399, 402, 403, 404]
    assert [r.reason for r in fp.rejections] == ["out_of_order"] * 2
    assert fp.held_stamp[11, 404] == pytest.approx(40.4 - 0.3)


def test_too_small_corruptions_are_refused_at_plan_time():
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.magnitude = 0\.05: too small"):
        FaultPlan.from_scenario(
            scenario([{"kind": "corrupt", "time": 20.0, "vehicle": 12, "value": "past_stamp", "magnitude": 0.05}])
        )
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.magnitude = 5\.0: too small to be surely detected"):
        FaultPlan.from_scenario(
            scenario([{"kind": "corrupt", "time": 20.0, "vehicle": 12, "value": "jump", "magnitude": 5.0}])
        )
    with pytest.raises(ScenarioError, match="first message is rejected"):
        FaultPlan.from_scenario(scenario([{"kind": "corrupt", "time": 0.0, "vehicle": 12, "value": "nan"}]))


def test_kills_and_timeout_policy_per_step():
    fp = FaultPlan.from_scenario(
        scenario(
            [{"kind": "kill_vehicle", "time": 5.0, "vehicle": 3}, {"kind": "kill_vehicle", "time": 2.0, "vehicle": 7}],
            "safety.timeout_policy=brake",
        )
    )
    assert fp.kills == [(20, 7), (50, 3)]
    acc = np.ones((2, 12))
    vel = np.full((2, 12), 10.0)
    fp.apply_timeouts(19, acc, vel, None)
    assert np.all(acc == 1.0)
    fp.apply_timeouts(50, acc, vel, np.zeros((2, 12)))
    assert np.all(acc[:, [2, 6]] == -3.0) and np.all(np.delete(acc, [2, 6], axis=1) == 1.0)
    hold = FaultPlan.from_scenario(scenario([{"kind": "kill_vehicle", "time": 5.0, "vehicle": 3}]))
    acc = np.ones((1, 12))
    hold.apply_timeouts(60, acc, np.ones((1, 12)), np.full((1, 12), 0.25))
    assert acc[0, 2] == 0.25 and acc[0, 3] == 1.0
    ((kind, vid, value, detail),) = hold.events_at(50)
    assert (kind, vid, detail) == ("kill_vehicle", 3, "kill_vehicle on vehicle 3") and math.isnan(value)


def test_models_without_the_leader_never_degrade():
    fp = FaultPlan.from_scenario(
        scenario([{"kind": "outage", "time": 10.0, "duration": 3.0}], "model.type=ovm", "model.a=1.0")
    )
    assert not fp.degraded.any()
    assert np.all(fp.channel.source[11, 100:130] == 99)  # the ring leader's broadcast is still held


def test_plan_degradation_equals_stepping_the_vehicle_nodes_watch():
    s = scenario(
        [
            {"kind": "outage", "time": 10.0, "duration": 3.0},
            {"kind": "drop", "time": 30.0, "duration": 10.0, "probability": 0.7, "vehicle": 12},
        ],
        "network.leader.jitter=0.2",
    )
    fp = FaultPlan.from_scenario(s)
    watch = FallbackWatch(controllers.get("povm"), "ovm", {12: fp.limits[12]})  # as a P-OVM vehicle node
    stepped = []
    for j in range(fp.steps + 1):
        watch.update(j * fp.dt, {12: float(fp.held_stamp[11, j])})
        stepped.append(watch.degraded)
    assert np.array_equal(np.asarray(stepped), fp.degraded)
    assert fp.degraded.any()


def test_base_channel_plan_object_is_not_modified():
    s = scenario([{"kind": "outage", "time": 10.0, "duration": 3.0}])
    base = channel_plan(s)
    before = base.source.copy(), base.lost.copy()
    FaultPlan(s.faults, s.safety, "povm", base, 1)
    assert np.array_equal(base.source, before[0]) and np.array_equal(base.lost, before[1])
    assert isinstance(base, ChannelPlan) and LinkImpairment().ideal


# --- the in-process engine under faults ----------------------------------------------------


def cosine_v(h, c):
    """README "Optimal velocity functions": the paper's cosine V (eq. ovf1)."""
    if h <= c["h_min"]:
        return 0.0
    if h >= c["h_max"]:
        return c["v_max"]
    return c["v_max"] / 2 * (1 - math.cos(math.pi * (h - c["h_min"]) / (c["h_max"] - c["h_min"])))


def triangular_v(h, c, length):
    """README: V_I with occupancy rho = l / h."""
    rho = length / h
    if rho <= c["rho_c"]:
        return c["v_max"]
    if rho >= c["rho_max"]:
        return 0.0
    return c["v_max"] * c["rho_c"] * (rho - c["rho_max"]) / (rho * (c["rho_c"] - c["rho_max"]))


def independent_loop(s, fp, x0, v0):
    """The documented equations, one vehicle at a time in plain Python (no product code but the
    fault plan's tables, whose rules the tests above check by hand): README "The models",
    "Conventions" (ring closure, open-road leader, Euler velocity and Heun position), "The channel
    model" (delivered = the source step's state, pre-start states extrapolated), degradation of
    leader-listening followers to OVM, and the kill timeout policies (hold, brake)."""
    s = s.to_dict()  # the mapping a bag stores: read here without the product's typed tree
    n, dt = s["vehicles"]["count"], s["simulation"]["dt"]
    steps = round(s["simulation"]["duration"] / dt)
    a, b, law = s["model"]["a"], s["model"].get("b", 0.0), s["model"]["type"]
    ov, ring = s["optimal_velocity"], s["road"]["type"] == "ring"
    length = s["vehicles"]["length"]
    V = (lambda h: cosine_v(h, ov)) if ov["type"] == "cosine" else (lambda h: triangular_v(h, ov, length))
    L = s["road"]["length"] if ring else None
    ld = s["leader"]
    brake, policy = s["safety"]["brake_deceleration"], s["safety"]["timeout_policy"]
    x = [[float(q) for q in x0]]
    v = [[float(q) for q in v0]]
    acc = []
    for j in range(steps + 1):

        def seen(k):  # sender k's position as the channel delivers it at slot j
            src = int(fp.channel.source[k - 1, j])
            return x[src][k - 1] if src >= 0 else x[0][k - 1] + v[0][k - 1] * src * dt

        row = []
        for i in range(1, n + 1):
            xi, vi = x[j][i - 1], v[j][i - 1]
            if fp.killed_from[i - 1] <= j:
                if policy == "hold":
                    row.append(acc[j - 1][i - 1] if j else 0.0)
                else:  # brake, but never reverse
                    row.append(-min(brake, max(vi, 0.0) / dt))
                continue
            if i == n and not ring:
                row.append((ld["v0"] + ld["amplitude"] * math.sin(2 * math.pi * (j + 1) * dt / ld["period"]) - vi) / dt)
                continue
            if i == n:  # ring closure: OVM on vehicle 1, sensitivity a (ovm, povm) or a + b (tovm)
                row.append((a + b if law == "tovm" else a) * (V(seen(1) + L - xi) - vi))
                continue
            mine = "ovm" if fp.degraded[j] and law in ("povm", "tovm") else law
            own = a * (V(seen(i + 1) - xi) - vi)
            look = V((seen(n) - xi) / (n - i)) - vi
            row.append({"ovm": own, "povm": a * look, "tovm": own + b * look}[mine])
        acc.append(row)
        if j < steps:
            v_next = [v[j][i] + row[i] * dt for i in range(n)]
            if not ring:  # the open-road leader's velocity is the sinusoid exactly
                v_next[-1] = ld["v0"] + ld["amplitude"] * math.sin(2 * math.pi * (j + 1) * dt / ld["period"])
            x.append([x[j][i] + (v[j][i] + v_next[i]) * dt / 2 for i in range(n)])
            v.append(v_next)
    return np.array(x), np.array(v), np.array(acc)


ENGINE_CASES = {
    "outage_povm": ([{"kind": "outage", "time": 10.0, "duration": 3.0}], []),
    "outage_tovm_delay": (
        [{"kind": "outage", "time": 10.0, "duration": 3.0}],
        ["model.type=tovm", "model.a=0.6", "model.b=0.6", "network.leader.delay=0.3"],
    ),
    "everything": (
        [
            {"kind": "drop", "time": 5.0, "duration": 5.0, "vehicle": 12, "probability": 0.6},
            {"kind": "reorder", "time": 12.0, "duration": 1.0, "vehicle": 11},
            {"kind": "duplicate", "time": 12.0, "duration": 1.0, "vehicle": 12},
            {"kind": "corrupt", "time": 15.0, "duration": 0.5, "vehicle": 12, "value": "jump"},
            {"kind": "corrupt", "time": 16.0, "vehicle": 1, "value": "inf", "field": "velocity"},
            {"kind": "clock_skew", "time": 18.0, "duration": 1.5, "vehicle": 12, "offset": 3.0},
            {"kind": "kill_vehicle", "time": 25.0, "vehicle": 4},
        ],
        ["network.leader.jitter=0.2", "simulation.duration=30"],
    ),
    "kill_brake": (
        [{"kind": "kill_vehicle", "time": 5.0, "vehicle": 12}],
        ["safety.timeout_policy=brake", "simulation.duration=20"],
    ),
    "open_road_outage": (
        [{"kind": "outage", "time": 10.0, "duration": 2.0}, {"kind": "kill_vehicle", "time": 20.0, "vehicle": 3}],
        [],
    ),
}


@pytest.mark.parametrize("case", sorted(ENGINE_CASES))
def test_engine_equals_an_independent_per_vehicle_loop_under_faults(case):
    from platoon_ros.engine import simulate

    faults, overrides = ENGINE_CASES[case]
    base = PAPER / "open_povm_a1p2_p10.yaml" if case.startswith("open") else CONFIG / "ring_povm.yaml"
    s = scenario(faults, *overrides, base=base)
    r = simulate(s)
    pos, vel, acc = independent_loop(s, FaultPlan.from_scenario(s), r.position[0, 0], r.velocity[0, 0])
    assert np.allclose(r.position[:, 0], pos, rtol=0, atol=1e-9)
    assert np.allclose(r.velocity[:, 0], vel, rtol=0, atol=1e-9)
    assert np.allclose(r.acceleration[:, 0], acc, rtol=0, atol=1e-9)
    # and the faults did change the run
    clean = simulate(load_scenario(base, overrides))
    assert not np.allclose(clean.position, r.position)


def test_engine_degrades_to_ovm_exactly_while_the_leader_is_stale():
    import paper_laws as control

    from platoon_ros.engine import simulate
    from platoon_ros.model.platoon import Platoon

    s = scenario([{"kind": "outage", "time": 10.0, "duration": 3.0}])
    r = simulate(s)
    p = Platoon.from_scenario(s)
    x, v, a = r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0]
    i = 5  # vehicle 6
    for j in (105, 115, 125, 135):
        ovm = control.ovm(p.V, p.a, x[j, i + 1] - x[j, i], v[j, i])
        povm = control.povm(p.V, p.a, x[min(j, 99), -1] - x[j, i], 12 - 6, v[j, i])
        expected = ovm if 110 <= j < 130 else povm if j < 130 else None
        if j == 135:
            expected = control.povm(p.V, p.a, x[j, -1] - x[j, i], 6, v[j, i])
        assert a[j, i] == pytest.approx(float(expected), abs=1e-12), j


def test_engine_without_faults_is_untouched_by_the_fault_layer():
    from platoon_ros.engine import simulate

    s = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml", ["network.leader.delay=0.5"])
    dup = scenario(
        [{"kind": "duplicate", "time": 1.0, "duration": 50.0, "vehicle": 12}],
        "network.leader.delay=0.5",
        base=PAPER / "sim1_1_povm_a0p8.yaml",
    )
    a, b = simulate(s), simulate(dup)
    assert np.array_equal(a.position, b.position)  # duplicates change nothing a receiver holds
    fp = FaultPlan.from_scenario(s)
    assert fp.channel is fp.link and not fp.active  # shared, not copied


def test_world_copies_through_receivers_give_the_plans_table():
    """What integration must reproduce: the world publishes ``FaultPlan.published`` (real values,
    corruptions applied), each vehicle keeps a ``Receiver`` per sender; the steps they hold are
    the plan's ``channel`` table, and their rejections are the plan's."""
    from platoon_ros.engine import simulate

    faults, overrides = ENGINE_CASES["everything"]
    s = scenario(faults, *overrides)
    fp = FaultPlan.from_scenario(s)
    r = simulate(s)
    pos, vel, acc = r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0]
    rejections = []
    for k in range(1, 13):
        rx = F.Receiver(fp.limits[k])
        for j in range(fp.steps + 1):
            for (stamp, x, v, _a, _u), c in zip(fp.published(k, j, pos, vel, acc, acc), fp.copies(k, j)):
                reason = rx.offer(j * fp.dt, stamp, x, v)
                if reason:
                    rejections.append(F.Rejection(j, k, c.step, reason))
            held = fp.channel.delivered(k, j, pos, vel, acc)
            assert rx.held.position == pytest.approx(held[1], abs=1e-12), (k, j)
    assert sorted(rejections, key=lambda r: (r.slot, r.sender)) == sorted(
        fp.rejections, key=lambda r: (r.slot, r.sender)
    )
    assert {r.reason for r in rejections} >= {"jump", "not_finite", "future", "out_of_order"}


def test_timeline_names_every_fault_and_reaction():
    fp = FaultPlan.from_scenario(
        scenario(
            [
                {"kind": "outage", "time": 10.0, "duration": 3.0},
                {"kind": "corrupt", "time": 20.0, "vehicle": 12, "value": "nan"},
                {"kind": "kill_vehicle", "time": 30.0, "vehicle": 5},
            ]
        )
    )
    kinds = [(e[0], e[1], e[2], e[3]) for e in fp.timeline()]
    assert kinds == [
        (100, F.FAULT, "outage", 12),
        (110, F.REACTION, "degraded", 0),
        (130, F.REACTION, "recovered", 0),
        (200, F.FAULT, "corrupt", 12),
        (200, F.REACTION, "rejected", 12),
        (300, F.FAULT, "kill_vehicle", 5),
        (300, F.REACTION, "timeout_policy", 5),
    ]
    degraded = fp.timeline()[1]
    assert degraded[4] == pytest.approx(1.1)  # the leader message's age when followers fell back


def test_inprocess_bag_records_faults_and_reactions(tmp_path):
    from platoon_ros import bag
    from platoon_ros.engine import simulate

    s = scenario([{"kind": "outage", "time": 10.0, "duration": 3.0}], "simulation.duration=20")
    bag.write_run(simulate(s), tmp_path / "run")
    run = bag.read_run(tmp_path / "run")
    faults = [(e["step"], e["category"], e["kind"]) for e in run.events if e["category"] in (F.FAULT, F.REACTION)]
    assert faults == [(100, F.FAULT, "outage"), (110, F.REACTION, "degraded"), (130, F.REACTION, "recovered")]
    assert run.scenario.faults == s.faults


# --- properties of any valid timeline ------------------------------------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_times = st.floats(0.0, 5.0).map(lambda t: round(t, 1))
_durations = st.floats(0.1, 3.0).map(lambda t: round(t, 1))
_vehicles = st.integers(1, 12)
FAULT_ENTRY = st.one_of(
    st.fixed_dictionaries({"kind": st.just("kill_vehicle"), "time": _times, "vehicle": _vehicles}),
    st.fixed_dictionaries(
        {"kind": st.just("outage"), "time": _times, "duration": _durations}, optional={"vehicle": _vehicles}
    ),
    st.fixed_dictionaries(
        {
            "kind": st.just("drop"),
            "time": _times,
            "vehicle": _vehicles,
            "duration": _durations,
            "probability": st.floats(0.05, 1.0),
        }
    ),
    st.fixed_dictionaries(
        {
            "kind": st.sampled_from(["duplicate", "reorder"]),
            "time": _times,
            "vehicle": _vehicles,
            "duration": _durations,
        }
    ),
    st.fixed_dictionaries(
        {
            "kind": st.just("corrupt"),
            "time": st.floats(0.2, 5.0).map(lambda t: round(t, 1)),
            "vehicle": _vehicles,
            "value": st.sampled_from(F.CORRUPTIONS),
        },
        optional={"duration": _durations},
    ),
    st.fixed_dictionaries(
        {
            "kind": st.just("clock_skew"),
            "time": _times,
            "vehicle": _vehicles,
            "offset": st.sampled_from([-5.0, -0.3, 0.2, 4.0]),
        },
        optional={"duration": _durations},
    ),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(FAULT_ENTRY, max_size=5),
    st.sampled_from(["povm", "tovm", "ovm"]),
    st.sampled_from([0.0, 0.3]),
    st.sampled_from(["hold", "brake"]),
)
def test_any_valid_timeline_gives_a_causal_plan_and_a_finite_run(faults, model, delay, policy):
    from platoon_ros.engine import simulate

    try:
        s = scenario(
            faults,
            "simulation.duration=6",
            f"model.type={model}",
            *(["model.b=0.3"] if model in ("tovm", "fovm") else []),
            f"network.leader.delay={delay}",
            f"safety.timeout_policy={policy}",
        )
        fp = FaultPlan.from_scenario(s)
    except ScenarioError as err:  # refused at plan time: one line, naming a fault
        assert "\n" not in str(err) and str(err).startswith("faults")
        return
    base = channel_plan(s)
    j = np.arange(fp.steps + 1)
    for k in range(1, 13):
        d = base.links[k].delay_steps(fp.dt)
        src = fp.channel.source[k - 1]
        assert np.all(src <= j - d)  # nothing is held before the channel could deliver it
        assert np.all(np.diff(fp.held_stamps(k)) >= -1e-9)  # receivers never go back in time
        assert np.all(j * fp.dt - fp.held_stamps(k) >= -fp.limits[k].future_tolerance - 1e-9)
        if not any(f.vehicle == k and f.kind != "kill_vehicle" for f in s.faults):
            assert np.array_equal(src, base.source[k - 1])  # untouched senders keep the channel's table
    assert {r.reason for r in fp.rejections} <= {"not_finite", "future", "out_of_order", "stale", "jump"}
    if model == "ovm":
        assert not fp.degraded.any()
    r = simulate(s)
    assert np.isfinite(r.position).all() and np.isfinite(r.velocity).all()
