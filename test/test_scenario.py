"""Scenario validation: every bad input is one line naming the key, exit status 2."""

import pytest
from conftest import CONFIG, PAPER, platoon_cli

from platoon_ros.model.spec import Leader, OptimalVelocity
from platoon_ros.scenario import ScenarioError, load_scenario

BAD_OVERRIDES = [
    ("model.type=foo", "model.type"),
    ("vehicles.count=-3", "vehicles.count"),
    ("simulation.dt=0", "simulation.dt"),
    ("simulation.dt=-0.1", "simulation.dt"),
    ("model.a=abc", "model.a"),
    ("model.zzz=1", "model.zzz"),
    ("road.type=square", "road.type"),
    ("optimal_velocity.type=linear", "optimal_velocity.type"),
    ("network.leader.loss=1.5", "network.leader.loss"),
    ("network.leader.delay=-1", "network.leader.delay"),
    ("initial.perturbation.position=[5, 0]", "initial.perturbation.position"),
    ("vehicles.count=2.5", "vehicles.count"),
    ("simulation.duration=.nan", "simulation.duration"),
    ("disturbances=[{time: 1.0, vehicle: 99, set_velocity: 1.0}]", "disturbances[0].vehicle"),
]


@pytest.mark.parametrize("override,key", BAD_OVERRIDES)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario(CONFIG / "ring_povm.yaml", [override])
    assert key in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: {type: povm\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="mapping"):
        load_scenario(top)


def test_defaults_are_filled_and_kept():
    s = load_scenario(CONFIG / "ring_povm.yaml")
    assert s.initial.headway == 22.0
    assert s.network.seed == 1
    assert s.simulation.time_mode == "lockstep"
    o = load_scenario(PAPER / "open_ovm_a1p2_p5.yaml")
    assert o.optimal_velocity == OptimalVelocity("triangular", {"v_max": 30.0, "rho_c": 5 / 37, "rho_max": 5 / 7})
    assert o.leader == Leader("sinusoid", v0=15.0, amplitude=5.0, period=5.0)


def test_every_paper_scenario_loads():
    files = sorted(PAPER.glob("*.yaml"))
    assert len(files) == 32  # 8 + 4 + 4 + 16 experiments
    for f in files:
        s = load_scenario(f)
        assert s.name == f.stem


@pytest.mark.parametrize(
    "args,needle",
    [
        (["run", "missing.yaml", "--out", "X"], "no such file"),
        (["run", str(CONFIG / "ring_povm.yaml"), "--set", "model.type=foo", "--out", "X"], "model.type"),
        (["run", str(CONFIG / "ring_povm.yaml"), "--set", "vehicles.count=-1", "--out", "X"], "vehicles.count"),
        (["run", str(CONFIG / "ring_povm.yaml"), "--set", "simulation.dt=0", "--out", "X"], "simulation.dt"),
        (["run", str(CONFIG / "ring_povm.yaml"), "--set", "model.a=x", "--out", "X"], "model.a"),
        (["run", str(CONFIG / "ring_povm.yaml"), "--set", "nokey", "--out", "X"], "dotted.key=value"),
        (["run", str(CONFIG / "ring_povm.yaml"), "--backend", "carla", "--out", "X"], "--backend"),
        (["run", str(CONFIG / "ring_povm.yaml")], "--out"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(args, needle, tmp_path):
    args = [str(tmp_path / a) if a == "X" else a for a in args]
    proc = platoon_cli(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0]
    assert "Traceback" not in proc.stderr


def test_cli_refuses_to_overwrite_without_force(tmp_path):
    out = tmp_path / "bag"
    assert platoon_cli("run", str(CONFIG / "ring_povm.yaml"), "--out", str(out)).returncode == 0
    again = platoon_cli("run", str(CONFIG / "ring_povm.yaml"), "--out", str(out))
    assert again.returncode == 2 and "--force" in again.stderr
    assert platoon_cli("run", str(CONFIG / "ring_povm.yaml"), "--out", str(out), "--force").returncode == 0


def test_closed_pipe_is_not_a_traceback(tmp_path):
    """`platoon ... | head` must not print a BrokenPipeError traceback."""
    import subprocess

    from conftest import VENV_BIN

    out = tmp_path / "bag"
    assert (
        platoon_cli("run", str(CONFIG / "ring_povm.yaml"), "--backend", "inprocess", "--out", str(out)).returncode == 0
    )
    bags = " ".join([str(out)] * 80)  # > 64 KiB of JSON, more than a pipe buffers
    cmd = f"{VENV_BIN / 'platoon'} analyze {bags} --json | head -c 1 >/dev/null"
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr
