"""``--force`` removes only what this tool wrote, and refuses (removing nothing) otherwise.

``run``: a bag's metadata.yaml and the files it names; ``paper``/``demo``: the files and
directories listed in DIR/.platoon-manifest.json. Everything is checked before anything
is removed; symbolic links are refused, not followed. Through the real CLI.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from conftest import CONFIG, platoon_cli

from platoon_ros import bag, outdir
from platoon_ros.errors import InputError

RING = str(CONFIG / "ring_povm.yaml")


def snapshot(root: Path) -> dict[str, tuple[str, bytes | str]]:
    """Every entry under root (links not followed): kind and content."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = ("dir", b"")
            elif p.is_file():
                out[rel] = ("file", p.read_bytes())
            else:
                out[rel] = ("other", b"")
    return out


def one_line_error(proc, command: str) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"platoon {command}: error: --out "), lines[0]
    return lines[0]


def run_bag(out: Path, *extra: str, timeout: float = 60):
    return platoon_cli("run", RING, "--backend", "inprocess", "--out", str(out), *extra, timeout=timeout)


@pytest.fixture
def bag_dir(tmp_path) -> Path:
    out = tmp_path / "bag"
    proc = run_bag(out, "--set", "simulation.duration=2")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    return out


def test_force_replaces_a_bag_this_tool_wrote(bag_dir):
    proc = run_bag(bag_dir, "--set", "simulation.duration=3", "--force")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in bag_dir.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    run = bag.read_run(bag_dir)
    assert run.step.tolist() == list(range(31))  # the new run (3 s / 0.1 s), not the old one (21 states)


def test_without_force_a_bag_is_kept(bag_dir):
    before = snapshot(bag_dir)
    line = one_line_error(run_bag(bag_dir), "run")
    assert "not empty" in line and "--force" in line
    assert snapshot(bag_dir) == before


@pytest.mark.parametrize("intruder", ["user_file", "user_mcap", "subdir", "symlink", "fifo", "dangling_symlink"])
def test_force_refuses_a_bag_dir_with_anything_else(bag_dir, tmp_path, intruder):
    outside = tmp_path / "outside.txt"
    outside.write_text("the user's, outside DIR")
    name = {
        "user_file": "notes.txt",
        "user_mcap": "mine.mcap",
        "subdir": "sub",
        "symlink": "link",
        "fifo": "pipe.mcap",
        "dangling_symlink": "zzz",
    }[intruder]
    target = bag_dir / name
    if intruder in ("user_file", "user_mcap"):
        target.write_text("the user's own file")
    elif intruder == "subdir":
        target.mkdir()
        (target / "keep.txt").write_text("keep")
    elif intruder == "symlink":
        target.symlink_to(outside)
    elif intruder == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to(tmp_path / "nothing-here")
    before, outside_before = snapshot(bag_dir), outside.read_bytes()
    line = one_line_error(run_bag(bag_dir, "--force", timeout=30), "run")
    assert repr(name) in line and "removes nothing" in line
    if intruder in ("symlink", "dangling_symlink"):
        assert "symbolic link" in line
    if intruder == "fifo":
        assert "FIFO" in line
    assert snapshot(bag_dir) == before  # nothing removed, not even the bag's own files
    assert outside.read_bytes() == outside_before


def test_force_refuses_a_dir_that_is_not_a_bag(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    (out / "data.mcap").write_bytes(b"\x89MCAP0\r\n")  # an .mcap, but no metadata.yaml of ours names it
    before = snapshot(out)
    line = one_line_error(run_bag(out, "--force"), "run")
    assert "'data.mcap'" in line and "metadata.yaml" in line
    assert snapshot(out) == before


def test_force_removes_only_what_metadata_names(bag_dir, tmp_path):
    """A metadata.yaml naming a path outside DIR, or the user's file inside, removes nothing more."""
    outside = tmp_path / "victim.txt"
    outside.write_text("outside DIR")
    meta = bag_dir / "metadata.yaml"
    meta.write_text(meta.read_text().replace("- bag_0.mcap", "- ../victim.txt", 1))
    before = snapshot(bag_dir)
    line = one_line_error(run_bag(bag_dir, "--force"), "run")
    assert "'bag_0.mcap'" in line and "not named" in line
    assert snapshot(bag_dir) == before and outside.read_text() == "outside DIR"


def test_force_refuses_a_metadata_yaml_that_is_not_a_file(tmp_path):
    out = tmp_path / "bag"
    out.mkdir()
    os.mkfifo(out / "metadata.yaml")
    line = one_line_error(run_bag(out, "--force", timeout=30), "run")
    assert "'metadata.yaml'" in line and "FIFO" in line
    assert (out / "metadata.yaml").exists()


def test_force_refuses_a_billion_laughs_metadata(tmp_path):
    out = tmp_path / "bag"
    out.mkdir()
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    (out / "metadata.yaml").write_text("\n".join(lines) + "\n")
    line = one_line_error(run_bag(out, "--force", timeout=30), "run")
    assert "aliases are expanded" in line and "removes nothing" in line
    assert (out / "metadata.yaml").exists()


@pytest.mark.parametrize("backend", ["inprocess", "ros"])
def test_a_symlinked_out_is_refused_and_not_followed(bag_dir, tmp_path, backend):
    link = tmp_path / "link"
    link.symlink_to(bag_dir)
    before = snapshot(bag_dir)
    proc = platoon_cli(
        "run",
        RING,
        "--backend",
        backend,
        "--out",
        str(link),
        "--force",
        timeout=60,
        env={"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    line = one_line_error(proc, "run")
    assert "symbolic link" in line and "[launcher]" not in proc.stderr
    assert snapshot(bag_dir) == before and link.is_symlink()


# --- paper and demo: the manifest -----------------------------------------------------------


def manifest_paths(root: Path) -> tuple[set[str], set[str]]:
    data = json.loads((root / outdir.MANIFEST).read_text())
    assert data["command"] == "paper"
    return {f["path"] for f in data["files"]}, set(data["dirs"])


def on_disk(root: Path) -> tuple[set[str], set[str]]:
    files, dirs = set(), set()
    for dirpath, dirnames, filenames in os.walk(root):
        rel = Path(dirpath).relative_to(root)
        files |= {str(rel / f) for f in filenames}
        dirs |= {str(rel / d) for d in dirnames}
    return files - {outdir.MANIFEST}, dirs


def test_paper_force_removes_only_its_manifest(tmp_path):
    out = tmp_path / "paper"
    first = platoon_cli("paper", "--out", str(out), timeout=900)
    assert first.returncode in (0, 1), first.stderr[-2000:]
    files, dirs = manifest_paths(out)
    assert (files, dirs) == on_disk(out)  # every file the command wrote, and nothing else
    assert {"report.md", "table1.csv", "claims.json", "metrics.json"} <= files and "figures" in dirs
    assert sum(f.startswith("bags/") and f.endswith(".mcap") for f in files) == 32

    # the user's files, at the top and inside a directory the command made: refused, nothing removed
    for intruder in (out / "my_notes.md", out / "figures" / "my_plot.png"):
        intruder.write_text("the user's")
        before = snapshot(out)
        line = one_line_error(platoon_cli("paper", "--out", str(out), "--force", timeout=60), "paper")
        assert repr(str(intruder.relative_to(out))) in line and "removes nothing" in line
        assert snapshot(out) == before
        intruder.unlink()
    # a symbolic link inside: refused, its target untouched
    target = tmp_path / "elsewhere.txt"
    target.write_text("outside")
    (out / "bags" / "link").symlink_to(target)
    line = one_line_error(platoon_cli("paper", "--out", str(out), "--force", timeout=60), "paper")
    assert "'bags/link'" in line and "symbolic link" in line
    (out / "bags" / "link").unlink()
    # a file the command wrote but the user changed since
    report = out / "report.md"
    report.write_text(report.read_text() + "\nmy remarks\n")
    line = one_line_error(platoon_cli("paper", "--out", str(out), "--force", timeout=60), "paper")
    assert "'report.md'" in line and "changed" in line
    assert report.read_text().endswith("my remarks\n")
    report.unlink()  # the user removes it: a listed file that no longer exists is fine

    second = platoon_cli("paper", "--out", str(out), "--force", timeout=900)
    assert second.returncode in (0, 1), second.stderr[-2000:]
    assert manifest_paths(out) == on_disk(out) and (out / "report.md").is_file()
    assert target.read_text() == "outside"


def test_paper_and_demo_refuse_a_dir_without_their_manifest(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the user's")
    for args, command in ((["paper", "--out", str(out), "--force"], "paper"), (["demo", "--out", str(out)], "demo")):
        line = one_line_error(platoon_cli(*args, timeout=60), command)
        assert "'keep.txt'" in line and f".platoon-manifest.json of 'platoon {command}'" in line
    assert snapshot(out) == {"keep.txt": ("file", b"the user's")}


def write_tree(root: Path, files: dict[str, str], dirs: list[str], command: str = "paper", extra=None) -> None:
    for d in dirs:
        (root / d).mkdir(parents=True, exist_ok=True)
    listed = []
    for rel, text in files.items():
        (root / rel).write_text(text)
        st = (root / rel).stat()
        listed.append({"path": rel, "size": st.st_size, "mtime_ns": st.st_mtime_ns})
    data = {"command": command, "files": listed + (extra or []), "dirs": dirs}
    (root / outdir.MANIFEST).write_text(json.dumps(data))


def test_prepare_tree_removes_exactly_the_listed_files(tmp_path):
    root = tmp_path / "t"
    root.mkdir()
    write_tree(
        root,
        {"a.txt": "1", "sub/b.txt": "2", "sub/deep/c.txt": "3"},
        ["sub", "sub/deep"],
        extra=[{"path": "gone.txt", "size": 1, "mtime_ns": 1}],
    )  # listed, no longer there
    assert outdir.prepare_tree(root, True, "paper") == root
    assert list(root.iterdir()) == []  # DIR itself stays, empty


@pytest.mark.parametrize(
    "manifest, needle",
    [
        ("{not json", "damaged"),
        ("[" * 100000 + "]" * 100000, "damaged"),  # nesting past the parser's recursion
        (json.dumps({"command": "demo", "files": [], "dirs": []}), "not from 'platoon paper'"),
        (
            json.dumps({"command": "paper", "files": [{"path": "../x", "size": 1, "mtime_ns": 1}], "dirs": []}),
            "damaged",
        ),
        (
            json.dumps({"command": "paper", "files": [{"path": "/etc/passwd", "size": 1, "mtime_ns": 1}], "dirs": []}),
            "damaged",
        ),
        (json.dumps({"command": "paper", "files": "everything", "dirs": []}), "damaged"),
    ],
)
def test_a_bad_manifest_removes_nothing(tmp_path, manifest, needle):
    victim = tmp_path / "x"
    victim.write_text("outside")
    root = tmp_path / "t"
    root.mkdir()
    (root / "report.md").write_text("r")
    (root / outdir.MANIFEST).write_text(manifest)
    before = snapshot(root)
    with pytest.raises(InputError, match=needle) as err:
        outdir.prepare_tree(root, True, "paper")
    assert "\n" not in str(err.value)
    assert snapshot(root) == before and victim.read_text() == "outside"


def test_demo_replaces_only_its_own_output(tmp_path):
    out = tmp_path / "demo"
    first = platoon_cli("demo", "--backend", "inprocess", "--out", str(out), timeout=300)
    assert first.returncode == 0, first.stderr
    data = json.loads((out / outdir.MANIFEST).read_text())
    assert data["command"] == "demo"
    assert ({f["path"] for f in data["files"]}, set(data["dirs"])) == on_disk(out)
    assert {"ovm/metadata.yaml", "povm/metadata.yaml", "plots/velocity_v6.png"} <= {f["path"] for f in data["files"]}
    mine = out / "plots" / "mine.txt"
    mine.write_text("the user's")
    before = snapshot(out)
    line = one_line_error(platoon_cli("demo", "--backend", "inprocess", "--out", str(out), timeout=60), "demo")
    assert "'plots/mine.txt'" in line and "removes nothing" in line
    assert snapshot(out) == before
    mine.unlink()
    second = platoon_cli("demo", "--backend", "inprocess", "--out", str(out), timeout=300)
    assert second.returncode == 0, second.stderr
    data = json.loads((out / outdir.MANIFEST).read_text())
    assert ({f["path"] for f in data["files"]}, set(data["dirs"])) == on_disk(out)
