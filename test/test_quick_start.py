"""The README quick start, pasted twice into a fresh directory, as a new user would (issue 16)."""

from __future__ import annotations

import re
import shlex
import subprocess

import pytest
from conftest import REPO, VENV_BIN


def quick_start() -> list[str]:
    """The quick start's command lines, as the README has them (comments dropped)."""
    text = (REPO / "README.md").read_text()
    block = re.search(r"## Quick start\n.*?```bash\n(.*?)```", text, re.S).group(1)
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


@pytest.mark.slow  # about 2 minutes on an idle 2-core machine (5 under load): every line twice, the paper too
def test_the_quick_start_works_pasted_twice(tmp_path):
    lines = quick_start()
    assert lines[0] == "P=.venv/bin/platoon" and any(" run " in f" {line} " for line in lines)
    (tmp_path / "config").symlink_to(REPO / "config")
    (tmp_path / ".venv").mkdir()
    (tmp_path / ".venv" / "bin").symlink_to(VENV_BIN)
    commands = []
    for line in lines[1:]:
        argv = [VENV_BIN / "platoon" if a == "$P" else a for a in shlex.split(line)]
        if argv[1] == "run":  # a short run: whether a second paste works does not depend on its length
            argv += ["--duration", "3"]
        commands.append([str(a) for a in argv])
    for paste in (1, 2):
        for argv in commands:
            proc = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600)
            assert proc.returncode == 0, f"paste {paste}: {' '.join(argv[1:])}: {proc.stderr[-2000:]}"
    # the second paste replaced what the first wrote, and nothing else is in the way
    for out in ("povm", "ovm16", "delayed"):
        assert (tmp_path / "runs" / out / "metadata.yaml").is_file()
    assert (tmp_path / "runs" / "paper" / "report.md").is_file()
