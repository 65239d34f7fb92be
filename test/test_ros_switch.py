"""A vehicle switching its controller mid-run on the ROS graph: a real lockstep run equals the engine
BIT FOR BIT, and both bags record the ``controller_switched`` events (``model.schedule``).

Each case switches between laws that read different inputs (OVM -> P-OVM reads the leader from the
switch on, IDM -> FollowerStopper, ACC -> Ploeg's CACC reads the predecessor's command and starts
its filter at 0), on a short ring with delayed links (and a lag for the CACC).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_ros_field_controllers import BASE, DELAY, LAG, RING, N, _run
from test_ros_guard import assert_bits_equal
from test_ros_runtime import live  # noqa: F401  (the fixture: runs stopped by pid, on failure too)

from platoon_ros import bag, engine
from platoon_ros.scenario import load_scenario

SWITCHES = {
    "ovm_to_povm": ("{type: ovm, a: 1.0}", "{type: povm, a: 1.0}", [2, 3], []),
    "idm_to_follower_stopper": ("{type: idm, T: 1.0, delta: 3.5}", "{type: follower_stopper, v_des: 6.0}", [1], []),
    "acc_to_cacc_ploeg": ("{type: acc, h: 0.9}", "{type: cacc_ploeg, h: 0.6, kp: 0.3}", [2, 4], LAG),
}
FROM_TIME = 3.95  # s: the switch takes effect at step 40, the first step at or after it


@pytest.mark.parametrize("case", list(SWITCHES))
def test_a_controller_switch_is_bit_identical_on_ros(live, case, tmp_path):  # noqa: F811
    base, new, ids, extra = SWITCHES[case]
    switch = f"vehicles.overrides=[{{ids: {ids}, model: {new}, from_time: {FROM_TIME}}}]"
    s, ref, rec, _out = _run(live, f"switch_{case}", [*BASE, f"model={base}", switch, *DELAY, *extra])
    assert [w.from_step for w in s.vehicles.switches] == [40]
    plain = engine.simulate(load_scenario(RING, [*BASE, f"model={base}", *DELAY, *extra]))
    assert np.array_equal(ref.acceleration[:40], plain.acceleration[:40])  # the base law up to the switch
    assert not np.array_equal(ref.acceleration[40:], plain.acceleration[40:])  # the new one from there
    want = [(40, 4, "controller_switched", i, 4.0) for i in ids]
    for events in (rec.events, bag.read_run(bag.write_run(ref, tmp_path / "engine")).events):
        got = [(e["step"], e["category"], e["kind"], e["vehicle_id"], e["value"]) for e in events]
        assert [e for e in got if e[2] == "controller_switched"] == want


def test_degradation_applies_to_the_law_active_after_the_switch(live, tmp_path):  # noqa: F811
    """ACC traffic; vehicle 2 switches to Ploeg's CACC at step 40, while its predecessor's broadcast is
    out (3 s to 6 s): from the switch it runs the CACC's fallback (ACC) until the link is fresh
    again, on both backends, and both report it the same way."""
    switch = "vehicles.overrides=[{ids: [2], model: {type: cacc_ploeg, h: 0.6, kp: 0.3}, from_time: 3.95}]"
    outage = "faults=[{kind: outage, time: 3.0, vehicle: 3, duration: 3.0}]"
    overrides = [*BASE, "model={type: acc, h: 0.9}", switch, outage, *LAG]
    ref = engine.simulate(load_scenario(RING, overrides))
    run = live("switch_degraded", str(RING), "--no-progress", *[f"--set={o}" for o in overrides])
    code, _ = run.finish(timeout=180)
    assert code == 3, run.stderr()  # a run with an injected fault ends with status 3
    rec = bag.read_run(run.out)
    assert_bits_equal(rec, ref)
    mine = bag.read_run(bag.write_run(ref, tmp_path / "engine")).events

    def reactions(events):
        kinds = ("degraded", "recovered", "controller_switched")
        return sorted((e["step"], e["kind"], e["vehicle_id"]) for e in events if e["kind"] in kinds)

    assert reactions(rec.events) == reactions(mine)
    assert [e for e in reactions(mine) if e[2] == 2][:2] == [(40, "controller_switched", 2), (40, "degraded", 2)]


def test_a_switch_to_a_leader_law_degrades_per_vehicle_on_both_backends(live, tmp_path):  # noqa: F811
    """OVM traffic; vehicles 2 and 3 switch to P-OVM at step 40 and the leader's broadcast is out from
    4.5 s to 6.5 s: each falls back to OVM and back, reported per vehicle by both backends."""
    switch = "vehicles.overrides=[{ids: [2, 3], model: {type: povm, a: 1.0}, from_time: 3.95}]"
    outage = f"faults=[{{kind: outage, time: 4.5, vehicle: {N}, duration: 2.0}}]"
    overrides = [*BASE, "model={type: ovm, a: 1.0}", switch, outage]
    ref = engine.simulate(load_scenario(RING, overrides))
    run = live("switch_leader_law", str(RING), "--no-progress", *[f"--set={o}" for o in overrides])
    code, _ = run.finish(timeout=180)
    assert code == 3, run.stderr()
    rec = bag.read_run(run.out)
    assert_bits_equal(rec, ref)
    mine = bag.read_run(bag.write_run(ref, tmp_path / "engine")).events

    def reactions(events):
        return sorted((e["step"], e["kind"], e["vehicle_id"]) for e in events if e["kind"] in ("degraded", "recovered"))

    got = reactions(mine)
    assert got == reactions(rec.events)
    assert {(kind, vid) for _, kind, vid in got} == {(k, v) for k in ("degraded", "recovered") for v in (2, 3)}
