"""A user's own controller as a separate package (examples/fvdm): installed, listed, run on both backends.

The package is installed into a temporary directory (``pip install --target``) and found through
``PYTHONPATH``, the way a user's environment finds it; nothing in platoon_ros names it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, platoon_cli

from platoon_ros import bag

EXAMPLE = REPO / "examples" / "fvdm"
SCENARIO = EXAMPLE / "config" / "ring_fvdm.yaml"


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory) -> dict[str, str]:
    target = tmp_path_factory.mktemp("site")
    build = tmp_path_factory.mktemp("build")
    got = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(target),
            str(EXAMPLE),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=build,
    )
    assert got.returncode == 0, got.stderr
    assert (target / "platoon_fvdm" / "fvdm.py").is_file()
    path = os.pathsep.join(p for p in (str(target), os.environ.get("PYTHONPATH", "")) if p)
    return {"PYTHONPATH": path}


def test_platoon_controllers_lists_the_plugin(plugin_env):
    got = platoon_cli("controllers", "--json", env=plugin_env)
    assert got.returncode == 0, got.stderr
    listed = {c["name"]: c for c in json.loads(got.stdout)}
    assert {"ovm", "povm", "tovm", "fovm", "fvdm"} <= set(listed)
    fvdm = listed["fvdm"]
    assert [(p["name"], p["default"], p["unit"]) for p in fvdm["params"]] == [
        ("kappa", 0.41, "1/s"),
        ("lambda", 0.5, "1/s"),
    ]
    assert fvdm["inputs"] == [{"source": "predecessor", "fields": ["position", "velocity"]}]
    # without the package on the path it is not there, and a scenario naming it is refused in one line
    got = platoon_cli("controllers", "--json")
    assert "fvdm" not in {c["name"] for c in json.loads(got.stdout)}
    got = platoon_cli("run", str(SCENARIO), "--backend", "inprocess", "--out", "/nonexistent/never")
    assert got.returncode == 2 and got.stderr.count("\n") == 1 and "model.type = 'fvdm'" in got.stderr


def test_an_unknown_parameter_names_the_known_ones(plugin_env, tmp_path):
    got = platoon_cli(
        "run",
        str(SCENARIO),
        "--set",
        "model.a=1",
        "--backend",
        "inprocess",
        "--out",
        str(tmp_path / "x"),
        env=plugin_env,
    )
    assert got.returncode == 2
    assert got.stderr.strip() == (
        "platoon run: error: model.a: unknown key for controller fvdm (known: type, kappa, lambda)"
    )


def run_inprocess(env: dict | None, out, sets: list[str]) -> bag.RecordedRun:
    """``platoon run SCENARIO --set ... --backend inprocess``, read back."""
    args = [a for s in sets for a in ("--set", s)]
    got = platoon_cli("run", str(SCENARIO), *args, "--backend", "inprocess", "--out", str(out), env=env)
    assert got.returncode == 0, got.stderr
    return bag.read_run(out)


def run_on_both_backends(env: dict, tmp_path, sets: list[str], per_process: int) -> bag.RecordedRun:
    """The scenario with ``sets`` in process and on ROS (``per_process`` vehicles a process): both
    complete and equal bit for bit in position, velocity and acceleration; the in-process run."""
    ra = run_inprocess(env, tmp_path / "inprocess", sets)
    args = [a for s in sets for a in ("--set", s)]
    b = tmp_path / "ros"
    got = platoon_cli(
        "run",
        str(SCENARIO),
        *args,
        "--vehicles-per-process",
        str(per_process),
        "--out",
        str(b),
        "--no-progress",
        env=env,
        timeout=300,
    )
    assert got.returncode == 0, got.stderr
    rb = bag.read_run(b)
    assert ra.complete and rb.complete
    for name in ("position", "velocity", "acceleration"):
        assert getattr(ra, name).tobytes() == getattr(rb, name).tobytes(), name
    return ra


def test_the_plugin_runs_bit_for_bit_equal_on_both_backends(plugin_env, tmp_path):
    ra = run_on_both_backends(plugin_env, tmp_path, ["simulation.duration=20"], 3)
    assert ra.position.shape == (201, 12)
    # the law itself, by hand at step 0: kappa [V(h) - v] + lambda (v_{i+1} - v_i), cosine V (7, 37, 20)
    x, v, acc = ra.position[0], ra.velocity[0], ra.acceleration[0]
    for i in range(11):
        h = x[i + 1] - x[i]
        s = min(max((h - 7.0) / 30.0, 0.0), 1.0)
        want = 0.41 * (10.0 * (1.0 - np.cos(np.pi * s)) - v[i]) + 0.5 * (v[i + 1] - v[i])
        assert acc[i] == pytest.approx(want, rel=1e-12, abs=1e-12)
    # the velocity term matters: OVM with a = kappa is another run
    ovm = run_inprocess(None, tmp_path / "ovm", ["simulation.duration=20", "model={type: ovm, a: 0.41}"])
    assert not np.array_equal(ovm.velocity, ra.velocity)


@pytest.mark.parametrize("lam", [0.5, 0.9])
def test_platoon_stability_analyses_the_plugin(plugin_env, lam):
    """``platoon stability --json`` on the user's law: the ring's spectrum equals FVDM's Fourier-mode closed
    form, lambda^2 + (kappa + lam - lam e) lambda - kappa V' (e - 1) = 0, e = exp(2 pi i j / N)."""
    import math

    got = platoon_cli("stability", str(SCENARIO), "--set", f"model.lambda={lam}", "--json", env=plugin_env)
    assert got.returncode == 0, got.stderr
    r = json.loads(got.stdout)
    kappa, vp, n = 0.41, math.pi / 3, 12
    modes = [np.exp(2j * math.pi * j / n) for j in range(1, n)]
    worst = max(float(np.roots([1.0, kappa + lam - lam * e, -kappa * vp * (e - 1.0)]).real.max()) for e in modes)
    assert r["vehicles"][0] == {"law": "fvdm", "params": {"kappa": 0.41, "lambda": lam}, "lag_tau": 0.0}
    assert r["continuous"]["max_real"] == pytest.approx(worst, abs=1e-8)
    assert r["continuous"]["verdict"] == ("stable" if worst < 0 else "unstable")


def test_the_plugin_with_lag_delay_loss_and_a_mix_is_bit_identical_on_ros(plugin_env, tmp_path):
    """The user's law under actuator lag, a delayed and lossy channel, mixed with IDM vehicles."""
    sets = [
        "simulation.duration=8",
        "dynamics={tau: 0.4, accel_max: .inf, decel_max: .inf}",
        "network.predecessor={delay: 0.2, jitter: 0.1, loss: 0.2}",
        "network.seed=2",
        "vehicles.mix={model: {type: idm, T: 1.0}, fraction: 0.3, seed: 1}",
    ]
    ra = run_on_both_backends(plugin_env, tmp_path, sets, 4)
    assert ra.position.shape == (81, 12)
    assert {o.model.type for o in ra.scenario.vehicles.overrides} == {"idm"}
    plain = run_inprocess(plugin_env, tmp_path / "p", ["simulation.duration=8"])
    assert not np.array_equal(plain.acceleration, ra.acceleration)  # the impairments acted
