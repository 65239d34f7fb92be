"""``--sumo-gui`` for real: sumo-gui (through TraCI) on a virtual X display (Xvfb, which
``make gui-tools`` installs from Debian), and its bag equals the libsumo run's, bit for bit."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess

from conftest import CONFIG, platoon_cli

HIGHWAY = CONFIG / "sumo_highway.yaml"
READY_S = 30.0  # how long Xvfb may take to open its display


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """Xvfb on a free display; returns once it accepts clients (-displayfd: it writes the
    display number to the pipe when ready)."""
    xvfb = shutil.which("Xvfb")
    assert xvfb, "Xvfb is missing: `make gui-tools` installs Debian's xvfb"
    read, write = os.pipe()
    proc = subprocess.Popen(
        [xvfb, "-displayfd", str(write), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    try:
        import select

        number = b""
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([read], [], [], READY_S)
            chunk = os.read(read, 16) if ready else b""
            assert chunk, "Xvfb did not open a display"
            number += chunk
    except BaseException:
        _stop(proc)
        raise
    finally:
        os.close(read)
    return proc, f":{int(number)}"


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _raw_messages(out) -> dict[str, list[bytes]]:
    from rosbags.rosbag2 import Reader

    got: dict[str, list[bytes]] = {}
    with Reader(out) as reader:
        for conn, stamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append((stamp, bytes(raw)))
    return got


def test_sumo_gui_on_a_virtual_display_gives_the_libsumo_bag(tmp_path):
    args = ["run", str(HIGHWAY), "--backend", "inprocess", "--no-progress", "--set", "simulation.duration=2"]
    args += ["--set", "world.seed=3"]
    proc, display = _start_xvfb()
    try:
        gui = platoon_cli(*args, "--sumo-gui", "--out", str(tmp_path / "gui"), env={"DISPLAY": display}, timeout=180)
    finally:
        _stop(proc)
    assert gui.returncode == 0, gui.stderr[-2000:]
    lib = platoon_cli(*args, "--out", str(tmp_path / "lib"), env={"DISPLAY": ""})
    assert lib.returncode == 0, lib.stderr[-2000:]
    a, b = _raw_messages(tmp_path / "gui"), _raw_messages(tmp_path / "lib")
    assert set(a) == set(b) and "/world/traffic" in a and len(a["/world/states"]) == 21
    for topic in a:
        if topic != "/world/scenario":  # (the scenario says world.gui: true)
            assert a[topic] == b[topic], topic
    assert max(len(m) for _, m in a["/world/traffic"]) > 100  # traffic was on the road
