"""Heterogeneous platoons and mixed traffic (``vehicles.overrides``, ``vehicles.mix``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIG, PAPER, platoon_cli

from platoon_ros import engine
from platoon_ros.scenario import load_scenario, resolve

RING = CONFIG / "ring_ovm.yaml"  # OVM a = 0.8, N = 12, L = 264, cosine V (7, 37, 20)
PERTURBED = "initial.perturbation={position: [0, 3], velocity: [0, 2], seed: 4}"


def V(h: float) -> float:
    s = min(max((h - 7.0) / 30.0, 0.0), 1.0)
    return 10.0 * (1.0 - math.cos(math.pi * s))


def test_a_mix_becomes_explicit_overrides_and_resolves_again_to_itself():
    s = load_scenario(RING, ["vehicles.mix={model: {type: povm, a: 1.2}, fraction: 0.3, seed: 5}"])
    (o,) = s.vehicles.overrides
    assert s.to_dict()["vehicles"]["mix"] is None and (o.model.type, dict(o.model.params)) == ("povm", {"a": 1.2})
    assert len(o.ids) == round(0.3 * 11) == 3 and set(o.ids) <= set(range(1, 12))
    want = sorted(int(i) for i in np.random.default_rng(5).choice(list(range(1, 12)), size=3, replace=False))
    assert list(o.ids) == want
    assert resolve(s.to_dict()) == s
    even = load_scenario(RING, ["vehicles.mix={model: {type: povm}, fraction: 0.5, placement: even}"])
    assert list(even.vehicles.overrides[0].ids) == [1, 3, 5, 7, 9, 11]  # 6 of 11, spread from the back
    none = load_scenario(RING, ["vehicles.mix={model: {type: povm}, fraction: 0}"])
    assert none.vehicles.overrides == ()


def test_each_vehicle_runs_its_own_law_by_hand():
    """Step 0 of a ring where vehicles 2 and 5 run P-OVM (a = 1.2), vehicle 12 (the ring leader) IDM,
    and the rest the scenario's OVM (a = 0.8): every command recomputed from the paper's formulas."""
    s = load_scenario(
        RING,
        [PERTURBED, "vehicles.overrides=[{ids: [2, 5], model: {type: povm, a: 1.2}}, {ids: [12], model: {type: idm}}]"],
    )
    r = engine.simulate(s)
    x, v, a = r.position[0, 0], r.velocity[0, 0], r.acceleration[0, 0]
    n, L = 12, 264.0
    for i in range(1, n + 1):
        k = i - 1
        if i in (2, 5):
            want = 1.2 * (V((x[-1] - x[k]) / (n - i)) - v[k])
        elif i == 12:  # IDM following vehicle 1 across the ring: gap = x_1 + L - x_N - l
            gap, dv = x[0] + L - x[k] - 5.0, v[k] - v[0]
            star = 2.0 + max(0.0, v[k] * 1.5 + v[k] * dv / (2 * math.sqrt(1.0 * 1.5)))
            want = 1.0 * (1 - (max(v[k], 0.0) / 30.0) ** 4 - (star / gap) ** 2)
        else:
            want = 0.8 * (V(x[k + 1] - x[k]) - v[k])
        assert a[k] == pytest.approx(want, rel=1e-12, abs=1e-12), i


def test_a_vehicle_with_its_own_lag():
    s = load_scenario(RING, [PERTURBED, "vehicles.overrides=[{ids: [4], dynamics: {tau: 0.8, decel_max: 0.5}}]"])
    r = engine.simulate(s)
    plain = engine.simulate(load_scenario(RING, [PERTURBED]))
    alpha = r.acceleration[:, 0, 3]
    assert alpha[0] == pytest.approx((1 - math.exp(-0.1 / 0.8)) * max(plain.acceleration[0, 0, 3], -0.5))
    assert alpha.min() >= -0.5 - 1e-12
    assert np.array_equal(r.acceleration[0, 0, :3], plain.acceleration[0, 0, :3])  # the others are point masses


@pytest.mark.parametrize(
    "value, message",
    [
        (
            "vehicles.overrides=[{ids: [3, 3], model: {type: povm}}]",
            "vehicles.overrides[0].ids: vehicle 3 is overridden twice",
        ),
        ("vehicles.overrides=[{ids: [13]}]", "vehicles.overrides[0].ids: 13 is not a vehicle id in 1..12"),
        (
            "vehicles.overrides=[{ids: [2], model: {type: povm, b: 1}}]",
            "vehicles.overrides[0].model.b: unknown key for controller povm (known: type, a)",
        ),
        (
            "vehicles.overrides=[{ids: [2], colour: red}]",
            "vehicles.overrides[0].colour: unknown key (known: ids, model, dynamics, from_time)",
        ),
        (
            "vehicles.mix={model: {type: povm}, fraction: 1.5}",
            "vehicles.mix.fraction = 1.5: must be a number in [0, 1]",
        ),
        ("vehicles.mix={fraction: 0.5}", "vehicles.mix.model: missing (the controller the mixed-in vehicles run)"),
    ],
)
def test_bad_overrides_are_one_line(value, message, tmp_path):
    got = platoon_cli("run", str(RING), "--set", value, "--backend", "inprocess", "--out", str(tmp_path / "x"))
    assert got.returncode == 2 and got.stderr.strip() == f"platoon run: error: {message}"


def test_the_open_road_leader_cannot_be_overridden(tmp_path):
    got = platoon_cli(
        "run",
        str(PAPER / "open_povm_a1p2_p10.yaml"),
        "--set",
        "vehicles.overrides=[{ids: [10]}]",
        "--backend",
        "inprocess",
        "--out",
        str(tmp_path / "x"),
    )
    assert got.returncode == 2
    assert (
        "vehicles.overrides[0].ids: 10 is not a vehicle id in 1..9 (the open-road leader is prescribed)" in got.stderr
    )
