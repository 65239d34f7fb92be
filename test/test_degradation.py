"""Degradation for the laws that use a link: a follower runs its controller's fallback while a
trigger link's held message is stale, on both backends.

The reference is a plain scalar loop over the laws' formulas written out here (Ploeg's CACC,
Rajamani's PATH CACC, constant time headway ACC), with the held message of each sender worked
out by hand from the outage (delivered messages stop at the outage's first step; stale once
older than ``safety.stale_after`` = 1 s), switching to ACC at the stale step and back at the
first fresh message. The engine must match it, and a ROS run the engine bit for bit, with
each vehicle's own ``degraded`` / ``recovered`` events and its commands' mode.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG
from test_ros_field_controllers import path, ploeg
from test_ros_guard import assert_bits_equal
from test_ros_runtime import live  # noqa: F401  (the fixture: runs stopped by pid, on failure too)

from platoon_ros import bag, codec, engine
from platoon_ros.model import controllers
from platoon_ros.model.degradation import FallbackWatch
from platoon_ros.model.faults import ReceiverLimits
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_ovm.yaml"
N, L, DT, STEPS = 5, 100.0, 0.1, 80
BASE = [f"vehicles.count={N}", f"road.length={L}", "simulation.duration=8", "initial.headway=20"]
OUTAGE_START, OUTAGE_END = 10, 30  # steps: time 1.0 s, duration 2.0 s
STALE_STEPS = 10  # stale_after 1 s, no delay or jitter: stale once the held message is > 10 steps old
PLOEG = {"h": 0.6, "kp": 0.3, "kd": 0.7}
PATH = {"spacing": 12.0, "c1": 0.5, "xi": 1.2, "omega_n": 0.4}
ACC_DEFAULTS = {"h": 1.2, "s0": 2.0, "k_s": 0.2, "k_v": 0.7}
CASES = {
    # law: (overrides, the sender in outage, the vehicles that degrade)
    "cacc_ploeg": (
        ["model={type: cacc_ploeg, h: 0.6, kp: 0.3}", "faults=[{kind: outage, time: 1.0, duration: 2.0, vehicle: 3}]"],
        3,
        [2],
    ),
    "cacc_path": (
        [
            "model={type: cacc_path, spacing: 12.0, omega_n: 0.4, xi: 1.2}",
            f"vehicles.overrides=[{{ids: [{N}], model: {{type: acc}}}}]",
            f"faults=[{{kind: outage, time: 1.0, duration: 2.0, vehicle: {N}}}]",
        ],
        N,
        [1, 2, 3, 4],
    ),
}


def acc(gap, v, v_pred, h, s0, k_s, k_v):
    return k_s * (gap - s0 - h * v) + k_v * (v_pred - v)


def held_step(k: int, j: int, down: int) -> int:
    """The step of the newest message of sender k delivered by slot j (ideal channel, outage on ``down``)."""
    if k == down and OUTAGE_START <= j < OUTAGE_END:
        return OUTAGE_START - 1
    return j


def hand_run(law: str, x0: np.ndarray, v0: np.ndarray, down: int, switch: bool = True):
    """(x, v, u, degraded) of the ring by the formulas, one vehicle and one step at a time
    (``switch=False``: the laws run on the stale messages, never falling back)."""
    x, v = np.zeros((STEPS + 1, N)), np.zeros((STEPS + 1, N))
    u = np.zeros((STEPS + 1, N))
    degraded = np.zeros((STEPS + 1, N), dtype=bool)
    x[0], v[0] = x0, v0
    memory = [0.0] * N
    for j in range(STEPS + 1):
        for i in range(1, N + 1):
            pred = i + 1 if i < N else 1
            shift = L if i == N else 0.0
            s = held_step(pred, j, down)
            gap = x[s, pred - 1] + shift - x[j, i - 1] - 5.0
            vi, vp = v[j, i - 1], v[s, pred - 1]
            up = u[s - 1, pred - 1] if s >= 1 else 0.0
            a_own = u[j - 1, i - 1] if j else 0.0  # no lag: the applied acceleration is the command
            if law == "cacc_ploeg":
                stale = i < N and j - s > STALE_STEPS
                own = ploeg(memory[i - 1], gap, vi, vp, a_own, up, PLOEG["h"], PLOEG["kp"], PLOEG["kd"], DT)
                memory[i - 1] = own  # the filter runs on while the fallback drives
                fallback = acc(gap, vi, vp, PLOEG["h"], 2.0, PLOEG["kp"], PLOEG["kd"])
            elif i == N:  # the ring leader: ACC on vehicle 1
                stale, own = False, acc(gap, vi, vp, **ACC_DEFAULTS)
            else:
                sl = held_step(N, j, down)
                stale = j - s > STALE_STEPS or j - sl > STALE_STEPS
                vl, ul = v[sl, N - 1], (u[sl - 1, N - 1] if sl >= 1 else 0.0)
                own = path(gap, vi, vp, up, vl, ul, PATH["spacing"], PATH["c1"], PATH["xi"], PATH["omega_n"])
                fallback = acc(gap, vi, vp, **ACC_DEFAULTS)
            u[j, i - 1] = fallback if stale and switch else own
            degraded[j, i - 1] = stale
        if j < STEPS:
            v[j + 1] = v[j] + u[j] * DT
            x[j + 1] = x[j] + 0.5 * (v[j] + v[j + 1]) * DT
    return x, v, u, degraded


@pytest.mark.parametrize("law", list(CASES))
def test_engine_degrades_as_the_hand_built_loop(law):
    overrides, down, who = CASES[law]
    s = load_scenario(RING, [*BASE, *overrides])
    ref = engine.simulate(s)
    x, v, u, degraded = hand_run(law, ref.position[0, 0], ref.velocity[0, 0], down)
    assert [i + 1 for i in range(N) if degraded[:, i].any()] == who
    for i in who:
        assert np.flatnonzero(degraded[:, i - 1]).tolist() == list(range(OUTAGE_START + STALE_STEPS, OUTAGE_END))
    np.testing.assert_allclose(ref.acceleration[:, 0], u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.position[:, 0], x, rtol=0, atol=1e-9)
    # the fallback changed the run: the same loop without switching is another run
    _x, _v, kept, _d = hand_run(law, ref.position[0, 0], ref.velocity[0, 0], down, switch=False)
    assert np.abs(kept - u).max() > 1e-3


def test_fallback_watch_switches_at_the_limit_on_any_trigger():
    limits = {2: ReceiverLimits(1.0, 60.0, 0.05, 0.1), 5: ReceiverLimits(1.5, 60.0, 0.05, 0.1)}
    w = FallbackWatch(controllers.get("cacc_path"), "acc", limits)
    assert w.update(2.0, {2: 1.0, 5: 0.5}) is None and w.law == "cacc_path"  # 1.0 and 1.5 s: at the limits
    assert w.update(2.1, {2: 1.0, 5: 2.0}) == "degraded" and w.law == "acc" and w.stalest == (2, pytest.approx(1.1))
    assert w.update(2.2, {2: 2.2, 5: 0.6}) is None and w.degraded  # now the leader's is stale (1.6 s)
    assert w.update(2.3, {2: 2.3, 5: 2.3}) == "recovered" and w.law == "cacc_path"
    assert w.update(2.4, {2: None, 5: 2.4}) == "degraded"  # nothing held at all is stale too


def _modes(out, i):
    got = {}
    for _t, data in bag.read_topic(out, f"/vehicle_{i}/cmd"):
        _stamp, _vid, step, _acc, mode = codec.decode_command(data)
        got[step] = mode
    return got


@pytest.mark.parametrize("law", list(CASES))
def test_ros_degrades_as_the_engine_with_events_and_modes(live, law):  # noqa: F811
    overrides, _down, who = CASES[law]
    s = load_scenario(RING, [*BASE, *overrides])
    ref = engine.simulate(s)
    args = [str(RING), "--vehicles-per-process", str(N), "--no-progress"]
    for o in [*BASE, *overrides]:
        args += ["--set", o]
    run = live(law, *args)
    code, _ = run.finish(timeout=180)
    assert code == 3, run.stderr()  # finished, with faults
    rec = bag.read_run(run.out)
    assert_bits_equal(rec, ref)
    first, back = OUTAGE_START + STALE_STEPS, OUTAGE_END
    reactions = sorted(
        (e["step"], e["kind"], e["vehicle_id"]) for e in rec.events if e["kind"] in ("degraded", "recovered")
    )
    assert reactions == sorted([(first, "degraded", i) for i in who] + [(back, "recovered", i) for i in who])
    for i in range(1, N + 1):
        modes = _modes(run.out, i)
        fallen = [j for j, m in modes.items() if m == "acc"]
        if law == "cacc_path" and i == N:
            assert set(modes.values()) == {"acc"}  # the ring leader drives ACC throughout
        elif i in who:
            assert fallen == list(range(first, back)), i
        else:
            assert fallen == [], i


def test_each_law_declares_its_trigger_links_and_the_senders_follow():
    from platoon_ros.model.degradation import triggers

    declared = {
        n: c.describe()["fallback_when"] for n, c in controllers.registry().items() if c().fallback(c.defaults())
    }
    assert declared == {
        "povm": ["leader"],
        "tovm": ["leader"],
        "cacc_ploeg": ["predecessor"],
        "cacc_path": ["predecessor", "leader"],
    }
    get = controllers.get
    assert triggers(get("cacc_path"), True, 2, 5) == (3, 5)
    assert triggers(get("cacc_path"), True, 4, 5) == (5,)  # its predecessor is its leader
    assert triggers(get("cacc_ploeg"), True, 5, 5) == ()  # the ring leader runs its closure
    assert triggers(get("povm"), False, 1, 5) == (5,)
    assert triggers(get("idm"), True, 1, 5) == ()  # no fallback: it keeps the held message
