"""Every controller on the ROS graph: real lockstep runs equal the engine BIT FOR BIT.

Each of the nine built-in laws runs on a short ring with actuator lag, a delayed predecessor link
and a delayed, jittered, lossy leader link (the fast set); a mix of CACC, ACC and IDM vehicles
runs too. The CACCs read their predecessor's (and leader's) commanded acceleration from the
broadcast (``platoon_msgs/VehicleState.command``): for them the bag's own messages are checked
against the laws written out here (Ploeg's and Rajamani's formulas), step by step, on what the
channel delivered. The slow set runs every law with lag, delay and loss one at a time.
The reference is always built from the scenario file and the same overrides.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIG
from test_ros_guard import assert_bits_equal
from test_ros_runtime import live  # noqa: F401  (the fixture: runs stopped by pid, on failure too)

from platoon_ros import bag, codec, engine
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_ovm.yaml"
N, L, DURATION = 5, 100.0, 8.0
BASE = [f"vehicles.count={N}", f"road.length={L}", f"simulation.duration={DURATION}", "initial.headway=20"]
LAG = ["dynamics={tau: 0.4, accel_max: .inf, decel_max: .inf}"]
DELAY = [
    "network.predecessor={delay: 0.2, jitter: 0.0, loss: 0.0}",
    "network.leader={delay: 0.3, jitter: 0.0, loss: 0.0}",
]
LOSS = [
    "network.predecessor={delay: 0.0, jitter: 0.1, loss: 0.2}",
    "network.leader={delay: 0.0, jitter: 0.1, loss: 0.2}",
]
IMPAIRED = LAG + [
    "network.predecessor={delay: 0.2, jitter: 0.0, loss: 0.0}",
    "network.leader={delay: 0.3, jitter: 0.2, loss: 0.2}",
    "network.seed=3",
]
LAWS = {
    "ovm": "{type: ovm, a: 1.0}",
    "povm": "{type: povm, a: 1.0}",
    "tovm": "{type: tovm, a: 0.6, b: 0.6}",
    "fovm": "{type: fovm, a: 0.8, b: 0.4}",
    "idm": "{type: idm, T: 1.0, delta: 3.5}",
    "acc": "{type: acc, h: 0.9}",
    "cacc_ploeg": "{type: cacc_ploeg, h: 0.6, kp: 0.3}",
    "cacc_path": "{type: cacc_path, spacing: 12.0, omega_n: 0.4, xi: 1.2}",
    "follower_stopper": "{type: follower_stopper, v_des: 6.0}",
}
# The PATH CACC closed on itself around a ring feeds the commands round the loop with gain 1 and
# diverges (vehicle speeds pass safety.max_speed within 8 s): its ring leader drives ACC instead.
OWN_RING_LEADER = {"cacc_path": [f"vehicles.overrides=[{{ids: [{N}], model: {{type: acc}}}}]"]}


def law_overrides(law: str) -> list[str]:
    return [*BASE, f"model={LAWS[law]}", *OWN_RING_LEADER.get(law, [])]


def _run(live, name, overrides, per_process=N):  # noqa: F811
    """(scenario, engine result, recorded run, bag directory) after checking the bits."""
    s = load_scenario(RING, overrides)
    ref = engine.simulate(s)
    args = [str(RING), "--vehicles-per-process", str(per_process), "--no-progress"]
    for o in overrides:
        args += ["--set", o]
    run = live(name, *args)
    code, _ = run.finish(timeout=180)
    assert code == 0, run.stderr()
    recorded = bag.read_run(run.out)
    assert_bits_equal(recorded, ref)
    assert recorded.scenario == s
    assert np.abs(ref.acceleration).max() > 0.05, "the law acted"
    # (beyond safety.max_speed the vehicles' receivers reject broadcasts, which the engine's ideal
    # channel does not model: a case must stay below it to be a fair comparison)
    assert np.abs(ref.velocity).max() < s.safety.max_speed
    return s, ref, recorded, run.out


# --- the CACCs written out (Plexe's MSCFModel_CC::_ploeg and ::_cacc), one vehicle at a time ----------------
def ploeg(u_prev, gap, v, v_pred, a_own, u_pred, h, kp, kd, dt):
    """Ploeg (2011) as Plexe discretises it; the standstill gap is 2 m."""
    return u_prev + dt / h * (-u_prev + kp * (gap - 2.0 - h * v) + kd * (v_pred - v - h * a_own) + u_pred)


def path(gap, v, v_pred, u_pred, v_lead, u_lead, spacing, c1, xi, wn):
    """Rajamani (2000), eq. 7.39 of his book."""
    r = math.sqrt(xi * xi - 1.0)
    a3 = -(2.0 * xi - c1 * (xi + r)) * wn
    a4 = -(xi + r) * wn * c1
    return (1.0 - c1) * u_pred + c1 * u_lead + a3 * (v - v_pred) + a4 * (v - v_lead) - wn * wn * (spacing - gap)


def _commands(out, i: int) -> np.ndarray:
    got = {}
    for _t, data in bag.read_topic(out, f"/vehicle_{i}/cmd"):
        _stamp, vid, step, acc, _mode = codec.decode_command(data)
        got[step] = acc
    return np.array([got[j] for j in range(len(got))])


def check_cacc_against_its_formula(out, scenario, rec) -> None:
    """Every command in the bag is the law applied to what the bag says vehicle i held at that slot:
    its own state (/world/states), the delivered broadcasts (/vehicle_<k>/position, their command
    field included), and its own command of the step before (its memory)."""
    s = scenario.to_dict()  # the mapping a bag stores: read here without the product's typed tree
    n, ring = s["vehicles"]["count"], s["road"]["length"]
    dt, length = s["simulation"]["dt"], s["vehicles"]["length"]
    law = {i: s["model"] for i in range(1, n + 1)}
    for o in s["vehicles"].get("overrides", ()):
        law.update({i: o["model"] for i in o["ids"] if "model" in o})
    cmd = {i: _commands(out, i) for i in range(1, n + 1)}
    held = {k: bag.read_broadcasts(out, f"/vehicle_{k}/position") for k in range(1, n + 1)}
    steps = rec.position.shape[0]
    for k in range(1, n + 1):  # the command field: what sender k commanded for the step its state ends
        described = np.rint(held[k]["stamp_ns"] / (dt * 1e9)).astype(int)
        want = np.where(described >= 1, cmd[k][np.maximum(described - 1, 0)], 0.0)
        assert held[k]["command"].tobytes() == want.tobytes(), k
    lagged = [np.abs(held[k]["command"] - held[k]["acceleration"]).max() for k in range(1, n + 1)]
    assert max(lagged) > 0.01, "under lag the command is not the applied acceleration"
    checked = [i for i in law if law[i]["type"] in ("cacc_ploeg", "cacc_path")]
    assert checked
    for i in checked:
        m = law[i]
        pred, lead = (1, 1) if i == n else (i + 1, n)  # the ring leader follows (and leads by) vehicle 1
        shift = ring if i == n else 0.0
        for j in range(steps):
            x, v = rec.position[j, i - 1], rec.velocity[j, i - 1]
            a_own = rec.acceleration[j - 1, i - 1] if j else 0.0
            p, q = held[pred], held[lead]
            gap = p["position"][j] + shift - x - length
            if m["type"] == "cacc_ploeg":
                u_prev = cmd[i][j - 1] if j else 0.0
                args = (m["h"], m["kp"], m["kd"], dt)
                want = ploeg(u_prev, gap, v, p["velocity"][j], a_own, p["command"][j], *args)
            else:
                args = (m["spacing"], m["c1"], m["xi"], m["omega_n"])
                want = path(gap, v, p["velocity"][j], p["command"][j], q["velocity"][j], q["command"][j], *args)
            assert cmd[i][j] == pytest.approx(want, rel=1e-12, abs=1e-12), (i, j)


@pytest.mark.parametrize("law", list(LAWS))
def test_every_law_with_lag_delay_and_loss_is_bit_identical_on_ros(live, law):  # noqa: F811
    s, ref, rec, out = _run(live, law, [*law_overrides(law), *IMPAIRED])
    plain = engine.simulate(load_scenario(RING, law_overrides(law)))
    assert not np.array_equal(ref.acceleration, plain.acceleration)  # the impairments did change the run
    if law.startswith("cacc"):
        check_cacc_against_its_formula(out, s, rec)


@pytest.mark.parametrize("law", ["cacc_ploeg", "cacc_path"])
def test_caccs_on_an_ideal_channel_are_bit_identical_on_ros(live, law):  # noqa: F811
    _run(live, law, law_overrides(law), per_process=2)


def test_a_mix_of_caccs_acc_and_idm_is_bit_identical_on_ros(live):  # noqa: F811
    """ACC traffic, 40 % Ploeg CACCs drawn by vehicles.mix, one PATH CACC and a lagged IDM ring leader:
    each CACC reads the command of whatever vehicle is ahead of it."""
    mix = [
        "vehicles.count=6",
        "road.length=120",
        "vehicles.overrides=[{ids: [6], model: {type: idm}, dynamics: {tau: 0.3}}, {ids: [2], model: {type: cacc_path}}]",
        "vehicles.mix={model: {type: cacc_ploeg, h: 0.7}, fraction: 0.4, seed: 4}",
    ]
    overrides = [*BASE, f"model={LAWS['acc']}", *mix, *DELAY]
    s, _ref, rec, out = _run(live, "mix", overrides, per_process=3)
    laws = {o.model.type for o in s.vehicles.overrides}
    assert {"cacc_ploeg", "cacc_path", "idm"} <= laws
    check_cacc_against_its_formula(out, s, rec)


@pytest.mark.slow
@pytest.mark.parametrize("impairment", ["lag", "delay", "loss"])
@pytest.mark.parametrize("law", list(LAWS))
def test_every_law_with_one_impairment_is_bit_identical_on_ros(live, law, impairment):  # noqa: F811
    extra = {"lag": LAG, "delay": DELAY, "loss": [*LOSS, "network.seed=5"]}[impairment]
    _run(live, f"{law}_{impairment}", [*law_overrides(law), *extra])
