"""Bad input files and values: one line naming what was wrong, exit status 2, no hang, little memory.

Through the real CLI (``platoon run``, ``stability``, ``bag info``, ``analyze``). A subprocess
timeout is the hang guard; the child's peak RSS (from wait4) shows that nothing expanded.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
from pathlib import Path

import pytest
from conftest import CONFIG, VENV_BIN

from platoon_ros import scenario as sc
from platoon_ros.ros import launcher
from platoon_ros.scenario import ScenarioError, load_scenario
from platoon_ros.untrusted import MAX_FILE_BYTES, MAX_METADATA_BYTES

RING = str(CONFIG / "ring_povm.yaml")
HANG_GUARD_S = 60  # far above the fraction of a second these take; only catches a hang
MAX_RSS_KB = 400_000  # the CLI itself needs ~100 MB; billion laughs took 3.4 GB


def platoon(*args: str, timeout: float = HANG_GUARD_S) -> tuple[int, str, int]:
    """(exit status, stderr, peak RSS in kB) of ``platoon ARGS``."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen(
        [str(VENV_BIN / "platoon"), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        env=env,
    )
    out: dict[str, bytes] = {}
    readers = [
        threading.Thread(target=lambda k, s: out.__setitem__(k, s.read()), args=(k, s))
        for k, s in (("stdout", proc.stdout), ("stderr", proc.stderr))
    ]
    for t in readers:
        t.start()
    for t in readers:
        t.join(timeout)
    if any(t.is_alive() for t in readers):
        proc.kill()
        os.wait4(proc.pid, 0)
        proc.returncode = -9
        raise AssertionError(f"platoon {' '.join(args)[:200]}: no exit within {timeout} s (hangs)")
    _pid, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stdout.close()
    proc.stderr.close()
    return proc.returncode, out["stderr"].decode(errors="replace"), usage.ru_maxrss


def assert_one_line(command: str, args: list[str], needle: str | tuple[str, ...]) -> str:
    code, err, rss = platoon(*args)
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith(f"platoon {command}: error: "), line
    for n in (needle,) if isinstance(needle, str) else needle:
        assert n in line, line
    assert len(line) < 400, line
    assert rss < MAX_RSS_KB, f"peak RSS {rss} kB"
    return line


def billion_laughs() -> str:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + "\n"  # 9^9 = 387 million strings once expanded


def deep_block(levels: int) -> str:
    return "".join("  " * i + f"k{i}:\n" for i in range(levels)) + "  " * levels + "x: 1\n"


# kind -> (how to make it at path p, a word of the one-line error)
def make_bad_file(kind: str, p: Path) -> str:
    if kind == "over_1_MB":
        p.write_text("# padding\n" * (MAX_FILE_BYTES // 10 + 1) + "name: big\n")
    elif kind == "billion_laughs":
        p.write_text(billion_laughs())
    elif kind == "deep_flow":
        p.write_text("name: " + "[" * 60 + "]" * 60 + "\n")
    elif kind == "deep_block":
        p.write_text(deep_block(60))
    elif kind == "not_utf8":
        p.write_bytes(b"name: caf\xe9\n")
    elif kind == "huge_integer":
        p.write_text("vehicles: {count: " + "9" * 5000 + "}\n")
    elif kind == "directory":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "device":
        return "/dev/zero"
    elif kind == "unreadable":
        return "/proc/self/mem"  # a regular file whose read fails (EIO), even for root
    elif kind == "under_a_file":
        p.write_text("name: x\n")
        return str(p / "scenario.yaml")
    elif kind == "missing":
        pass
    return str(p)


BAD_FILES = {
    "over_1_MB": f"over the limit of {MAX_FILE_BYTES} bytes",
    "billion_laughs": "aliases are expanded",
    "deep_flow": "nested deeper than 50 levels",
    "deep_block": "nested deeper than 50 levels",
    "not_utf8": "not UTF-8",
    "huge_integer": "integer of more than 64 characters",
    "directory": "is a directory",
    "fifo": "not a regular file",
    "device": "not a regular file",
    "unreadable": "cannot be read",
    "under_a_file": "cannot be read",
    "missing": "no such file",
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.parametrize("command", ["run", "stability"])
def test_bad_scenario_files(command, kind, tmp_path):
    path = make_bad_file(kind, tmp_path / "scenario.yaml")
    args = [command, path] + (["--backend", "inprocess", "--out", str(tmp_path / "out")] if command == "run" else [])
    assert_one_line(command, args, ("scenario file", BAD_FILES[kind]))
    assert not (tmp_path / "out").exists()


def test_a_bad_scenario_on_the_ros_backend_starts_nothing(tmp_path):
    path = make_bad_file("billion_laughs", tmp_path / "s.yaml")
    line = assert_one_line(
        "run", ["run", path, "--backend", "ros", "--out", str(tmp_path / "out")], "aliases are expanded"
    )
    assert "[launcher]" not in line and not (tmp_path / "out").exists()


def bad_bag(kind: str, d: Path, good: Path) -> str:
    """A bag directory (or path) that must be refused; ``good`` is a real bag to borrow from."""
    d.mkdir()
    meta = d / "metadata.yaml"
    if kind == "metadata_billion_laughs":
        meta.write_text(billion_laughs())
    elif kind == "metadata_fifo":
        os.mkfifo(meta)
    elif kind == "metadata_deep":
        meta.write_text("rosbag2_bagfile_information: " + "{a: " * 80 + "1" + "}" * 80 + "\n")
    elif kind == "metadata_not_utf8":
        meta.write_bytes(b"rosbag2_bagfile_information: \xff\n")
    elif kind == "metadata_over_its_limit":
        meta.write_text("# x\n" * (MAX_METADATA_BYTES // 4 + 1))
    elif kind == "metadata_names_a_fifo":
        meta.write_text((good / "metadata.yaml").read_text().replace("bag_0.mcap", "pipe.mcap"))
        os.mkfifo(d / "pipe.mcap")
    elif kind == "mcap_fifo":
        os.mkfifo(d / "x.mcap")
    elif kind == "mcap_link_to_device":
        (d / "x.mcap").symlink_to("/dev/zero")
    elif kind == "bag_is_a_fifo":
        os.mkfifo(d / "bag.mcap")
        return str(d / "bag.mcap")
    elif kind == "bag_is_a_device":
        return "/dev/zero"
    return str(d)


BAD_BAGS = {
    "metadata_billion_laughs": "aliases are expanded",
    "metadata_fifo": "not a regular file",
    "metadata_deep": "nested deeper than 50 levels",
    "metadata_not_utf8": "not UTF-8",
    "metadata_over_its_limit": f"over the limit of {MAX_METADATA_BYTES} bytes",
    "metadata_names_a_fifo": "not a regular file",
    "mcap_fifo": "not a regular file",
    "mcap_link_to_device": "not a regular file",
    "bag_is_a_fifo": "not a regular file",
    "bag_is_a_device": "not a regular file",
}


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory) -> Path:
    from platoon_ros import bag, engine

    out = tmp_path_factory.mktemp("good") / "bag"
    bag.write_run(engine.simulate(load_scenario(RING, ["simulation.duration=1"])), out)
    return out


@pytest.mark.parametrize("kind", sorted(BAD_BAGS))
@pytest.mark.parametrize("command", [["bag", "info"], ["analyze"]])
def test_bad_bags(command, kind, tmp_path, good_bag):
    path = bad_bag(kind, tmp_path / "b", good_bag)
    assert_one_line(command[0], [*command, path], BAD_BAGS[kind])


# --- values -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "override, needles",
    [
        ("simulation.duration=1.0e9", ("simulation.duration", "10,000,000,000 steps", "limit of 10^7 steps")),
        ("simulation.duration=1e9", ("simulation.duration", "10,000,000,000 steps", "limit of 10^7 steps")),
        ("simulation.dt=1e-9", ("simulation.dt", "60,000,000,000 steps", "limit of 10^7 steps")),
        (
            "disturbances=[{time: 1, vehicle: 2, set_velocity: 1.0e+308}]",
            ("disturbances[0].set_velocity = 1e+308", "safety.max_speed", "60"),
        ),
        (
            "disturbances=[{time: 1, vehicle: 2, acceleration: -1e5, duration: 1}]",
            ("disturbances[0].acceleration = -100000.0", "[-100, 100] m/s^2"),
        ),
        ("disturbances=[{time: 1, vehicle: 2, acceleration: -3, duration: .inf}]", ("disturbances[0].duration",)),
        ("vehicles.count=100000", ("vehicles.count = 100000", "limit of 1000 vehicles")),
        ("model.a=" + "x" * 20000, ("model.a = 'xxxx", "...")),  # the value cut short
        ("model.a=" + "1" * 100, ("--set model.a", "integer of more than 64 characters")),
        ("disturbances=" + "[" * 60 + "]" * 60, ("--set disturbances", "nested deeper than 50 levels")),
        ("faults=[{kind: outage, time: 1, duration: 1, " + "y" * 500 + ": 1}]", ("faults[0].'yyyy", "unknown key")),
    ],
)
def test_bad_values_name_the_key_in_one_short_line(override, needles, tmp_path):
    assert_one_line(
        "run", ["run", RING, "--backend", "inprocess", "--set", override, "--out", str(tmp_path / "o")], needles
    )


def test_yaml_1_1_numbers_are_numbers():
    s = load_scenario(RING, ["simulation.duration=1e1", "model.a=8.0e-1", "simulation.dt=.1"])
    assert s.simulation.duration == 10.0 and s.model["a"] == 0.8 and s.steps == 100


def test_disturbance_bounds_are_inclusive():
    ok = load_scenario(
        RING,
        [
            "disturbances=[{time: 1, vehicle: 2, set_velocity: -60}, "
            "{time: 2, vehicle: 3, acceleration: 100, duration: 1}]"
        ],
    )
    assert [d.set_velocity if d.acceleration is None else d.acceleration for d in ok.disturbances] == [-60, 100]
    with pytest.raises(ScenarioError, match=r"disturbances\[0\].set_velocity = 60.5"):
        load_scenario(RING, ["disturbances=[{time: 1, vehicle: 2, set_velocity: 60.5}]"])
    raised = load_scenario(RING, ["safety.max_speed=80", "disturbances=[{time: 1, vehicle: 2, set_velocity: 70}]"])
    assert raised.disturbances[0].set_velocity == 70
    with pytest.raises(ScenarioError, match=r"disturbances\[0\].acceleration = -100.5"):
        load_scenario(RING, ["disturbances=[{time: 1, vehicle: 2, acceleration: -100.5, duration: 1}]"])


def test_the_size_limits():
    # 1000 vehicles at the paper's 22 m headway; 1000 * (24999 + 1) state values is the limit itself
    big = load_scenario(RING, ["vehicles.count=1000", "road.length=22000", "simulation.duration=2499.9"])
    assert big.vehicles.count == 1000 and big.steps == 24999
    with pytest.raises(ScenarioError, match=r"1000 \* 25001: over the limit of 25,000,000 state values"):
        load_scenario(RING, ["vehicles.count=1000", "road.length=22000", "simulation.duration=2500"])
    with pytest.raises(ScenarioError, match="vehicles.count = 1001: over the limit of 1000"):
        load_scenario(RING, ["vehicles.count=1001", "road.length=22022"])
    # 10^7 steps exactly is allowed (2 vehicles), one more is not
    assert (
        load_scenario(
            RING, ["vehicles.count=2", "road.length=44", "simulation.dt=0.5", "simulation.duration=5000000"]
        ).steps
        == 10_000_000
    )
    with pytest.raises(ScenarioError, match=r"= 10,000,001 steps: over the limit of 10\^7 steps"):
        load_scenario(
            RING, ["vehicles.count=2", "road.length=44", "simulation.dt=0.5", "simulation.duration=5000000.5"]
        )


def test_the_event_limits():
    import yaml

    raw = yaml.safe_load(Path(RING).read_text())
    dist = {"time": 1.0, "vehicle": 2, "set_velocity": 5.0}
    ok = sc.resolve({**raw, "disturbances": [dist] * 10000})
    assert len(ok.disturbances) == 10000
    with pytest.raises(ScenarioError, match="disturbances: 10001 entries, over the limit of 10000"):
        sc.resolve({**raw, "disturbances": [dist] * 10001})
    with pytest.raises(ScenarioError, match="faults: 10001 entries, over the limit of 10000"):
        sc.resolve({**raw, "faults": [{"kind": "kill_vehicle", "time": 1.0, "vehicle": 2}] * 10001})


def validate(count: int, per_process: int) -> None:
    launcher.validate(
        vehicles_per_process=per_process, domain_id=None, time_mode=None, step_timeout=5.0, start_hold=0.0, count=count
    )


def test_the_process_limit():
    assert launcher.MAX_PROCESSES == 128
    validate(128, 1)  # 128 processes
    validate(1000, 8)  # ceil(1000 / 8) = 125
    with pytest.raises(
        launcher.LaunchError,
        match=r"129 vehicle processes, over the limit of 128 \(raise "
        r"--vehicles-per-process to at least 2\)",
    ):
        validate(129, 1)
    with pytest.raises(launcher.LaunchError, match=r"143 vehicle processes.*at least 8"):
        validate(1000, 7)  # ceil(1000 / 7) = 143; ceil(1000 / 128) = 8
    with pytest.raises(launcher.LaunchError, match="vehicles.count = 1001"):
        validate(1001, 100)


def test_too_many_processes_is_refused_before_anything_starts(tmp_path):
    line = assert_one_line(
        "run",
        [
            "run",
            RING,
            "--backend",
            "ros",
            "--set",
            "vehicles.count=200",
            "--set",
            "road.length=4400",
            "--out",
            str(tmp_path / "o"),
        ],
        ("200 vehicles would need 200 vehicle processes", "at least 2"),
    )
    assert "[launcher]" not in line and not (tmp_path / "o").exists()


# --- --out that cannot be written ----------------------------------------------------------------


@pytest.mark.parametrize("backend", ["inprocess", "ros"])
@pytest.mark.parametrize("case", ["under_a_file", "sysfs", "a_file", "symlink"])
def test_unusable_out(case, backend, tmp_path):
    (tmp_path / "file").write_text("the user's")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    out, needle = {
        "under_a_file": (tmp_path / "file" / "bag", "Not a directory"),
        "sysfs": (Path("/sys/platoon_ros_test_out"), "cannot be created"),
        "a_file": (tmp_path / "file", "not a directory"),
        "symlink": (tmp_path / "link", "symbolic link"),
    }[case]
    line = assert_one_line("run", ["run", RING, "--backend", backend, "--out", str(out)], ("--out", needle))
    assert "steps in" not in line
    assert (tmp_path / "file").read_text() == "the user's" and list((tmp_path / "real").iterdir()) == []


@pytest.mark.parametrize("backend", ["inprocess", "ros"])
def test_read_only_out(backend, tmp_path):
    """--out on a read-only file system (a tmpfs mounted ro in a private user and mount namespace)."""
    unshare = shutil.which("unshare")
    assert unshare, "util-linux unshare is needed for this test"
    ro = tmp_path / "ro"
    ro.mkdir()
    script = (
        f'mount -t tmpfs -o ro tmpfs "{ro}" && exec "{VENV_BIN / "platoon"}" run "{RING}" '
        f'--backend {backend} --out "{ro}/bag"'
    )
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [unshare, "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=HANG_GUARD_S, env=env
    )
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("platoon run: error: --out") and "Read-only file system" in line, line
    assert "[launcher]" not in proc.stderr
