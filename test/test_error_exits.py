"""Every command maps the error root the same way: an InputError is one line and exit status 2,
any other PlatoonError one line and exit status 1, never a traceback.

Real processes: ``platoon`` and ``python -m platoon_ros.ros.vehicle_node`` as a user starts them.
No run here gets as far as starting a DDS participant except the vehicle-node cases, which hold
a leased domain on loopback.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys

import pytest
from conftest import CONFIG, VENV_BIN

from platoon_ros.ros import domain

RING = CONFIG / "ring_povm.yaml"
ALL_HELD = (
    f"no free ROS domain id in {domain.DOMAIN_IDS.start}..{domain.DOMAIN_IDS.stop - 1}: "
    f"every one is held by a run on this machine"
)


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    """A private domain lock directory, for this test and the processes it starts."""
    d = tmp_path / "locks"
    monkeypatch.setenv("PLATOON_DOMAIN_LOCK_DIR", str(d))
    return d


@pytest.fixture
def every_domain_held(lock_dir):
    leases = [domain.acquire(i) for i in domain.DOMAIN_IDS]
    try:
        yield leases
    finally:
        for lease in leases:
            lease.close()


def platoon(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run(
        [str(VENV_BIN / "platoon"), *args], capture_output=True, text=True, timeout=timeout, env=env, **kw
    )


def one_line(stderr: str) -> str:
    """The only line on stderr (progress lines in brackets aside); fails on a traceback."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if not ln.startswith("[")]
    assert len(lines) == 1, stderr
    return lines[0]


# --- another PlatoonError: exit 1 ---------------------------------------------------------------


def test_demo_on_ros_with_no_free_domain_is_one_line_and_exit_1(every_domain_held, tmp_path):
    """It used to be a LaunchError traceback: the demo called the launcher outside the CLI's mapping."""
    proc = platoon("demo", "--backend", "ros", "--out", str(tmp_path / "demo"))
    assert proc.returncode == 1, proc.stderr
    assert one_line(proc.stderr) == f"platoon demo: error: {ALL_HELD}"


def test_paper_on_ros_with_no_free_domain_is_one_line_and_exit_1(every_domain_held, tmp_path):
    proc = platoon("paper", "--backend", "ros", "--out", str(tmp_path / "paper"))
    assert proc.returncode == 1, proc.stderr
    assert one_line(proc.stderr) == f"platoon paper: error: {ALL_HELD}"


@pytest.mark.parametrize("live", [False, True], ids=["launcher", "foxglove"])
def test_a_held_domain_id_is_one_line_and_exit_1(lock_dir, tmp_path, live):
    """Not bad input (the id is valid; another run holds it): exit 1, with or without the live view."""
    with domain.acquire(7):
        proc = platoon(
            "run",
            str(RING),
            "--backend",
            "ros",
            "--domain-id",
            "7",
            "--out",
            str(tmp_path / "bag"),
            *(["--foxglove", "0", "--foxglove-wait", "0"] if live else []),
        )
    assert proc.returncode == 1, proc.stderr
    assert one_line(proc.stderr) == "platoon run: error: --domain-id 7: another platoon run on this machine holds it"


def _limit_file_size():
    # a file may grow to 64 KiB; a write past it fails with EFBIG instead of killing the process
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 << 10, 64 << 10))


def test_a_failed_bag_write_in_process_is_exit_1_not_bad_input(tmp_path):
    """BagWriteFailed is a failure (as on the ROS backend), no longer a BagError with exit 2."""
    out = tmp_path / "bag"
    proc = platoon("run", str(RING), "--backend", "inprocess", "--out", str(out), preexec_fn=_limit_file_size)
    assert proc.returncode == 1, proc.stderr
    assert one_line(proc.stderr) == (
        f"platoon run: error: writing {str(out / 'bag_0.mcap')!r} failed: File too large (EFBIG)"
    )


# --- an InputError: exit 2 ----------------------------------------------------------------------


def test_a_launcher_argument_is_one_line_and_exit_2(tmp_path):
    out = tmp_path / "bag"
    proc = platoon("run", str(RING), "--backend", "ros", "--step-timeout", "0", "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert one_line(proc.stderr) == "platoon run: error: --step-timeout 0.0: must be > 0 seconds"
    assert not out.exists()  # refused before --out is touched


def test_a_bad_bag_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "nobag").mkdir()
    proc = platoon("analyze", str(tmp_path / "nobag"))
    assert proc.returncode == 2, proc.stderr
    assert one_line(proc.stderr).startswith("platoon analyze: error: bag ")


# --- the vehicle node's main ----------------------------------------------------------------------


def vehicle_node(args: list[str], lease, prelude: str = "") -> subprocess.CompletedProcess:
    code = (
        f"import sys\n{prelude}\nfrom platoon_ros.ros import vehicle_node as vn\n"
        f"sys.argv = ['vehicle_node', *{args!r}]\nvn.main_exit()\n"
    )
    env = {**os.environ, **domain.ros_environment(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)


def test_vehicle_node_bad_input_is_one_line_and_exit_2(lock_dir, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicles: {count: 1}\n")
    with domain.acquire() as lease:
        ids = vehicle_node(["--vehicle-ids", "0"], lease)
        scenario = vehicle_node(["--ros-args", "-p", "vehicle_id:=1", "-p", f"scenario_file:={bad}"], lease)
    assert ids.returncode == 2, ids.stderr
    assert one_line(ids.stderr) == "vehicle_node: error: --vehicle-ids '0': must be distinct ids >= 1"
    assert scenario.returncode == 2, scenario.stderr
    assert one_line(scenario.stderr) == "vehicle_node: error: vehicles.count = 1: must be a whole number >= 2"


def test_vehicle_node_other_platoon_error_is_one_line_and_exit_1(lock_dir):
    """A PlatoonError that is not bad input (injected where the node builds its platoon)."""
    prelude = (
        "from platoon_ros.errors import PlatoonError\n"
        "from platoon_ros.model.platoon import Platoon\n"
        "def refuse(cls, s):\n"
        "    raise PlatoonError('injected: no platoon today')\n"
        "Platoon.from_scenario = classmethod(refuse)\n"
    )
    with domain.acquire() as lease:
        proc = vehicle_node(["--ros-args", "-p", "vehicle_id:=1", "-p", f"scenario_file:={RING}"], lease, prelude)
    assert proc.returncode == 1, proc.stderr
    assert one_line(proc.stderr) == "vehicle_node: error: injected: no platoon today"
