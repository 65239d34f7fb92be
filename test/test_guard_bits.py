"""The guard of the rebuild: the engine's bits on every pinned case are those of the guard commit.

``test/guard/engine_bits.json`` holds one sha256 per case (``test/guard/cases.py``) of every
recorded state, written at the commit it names. On a machine with the same numpy and SIMD
dispatch the digests are compared as they are; elsewhere the reference is recomputed on this
machine by the guard commit's own code (``git archive``), so the guard still compares old code
with new, bit for bit.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "guard"))

import cases  # noqa: E402

PINNED = json.loads((HERE / "guard" / "engine_bits.json").read_text())


def _reference_on_this_machine(tmp: Path) -> dict[str, str]:
    repo = HERE.parent
    got = subprocess.run(
        ["git", "archive", PINNED["commit"], "platoon_ros", "test/guard/cases.py", "config"],
        capture_output=True,
        cwd=repo,
    )
    if got.returncode != 0:
        pytest.fail(
            f"guard: machine {cases.machine()!r} differs from the pinned {PINNED['machine']!r} and the guard "
            f"commit {PINNED['commit'][:12]} is not in this clone: {got.stderr.decode().strip()}"
        )
    with tarfile.open(fileobj=io.BytesIO(got.stdout)) as tar:
        tar.extractall(tmp, filter="data")
    code = (
        "import json, sys; sys.path.insert(0, 'test/guard'); import cases; "
        "print(json.dumps({n: cases.run_case(n) for n in cases.CASES}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp,
        env={"PYTHONPATH": str(tmp), "PATH": "/usr/bin:/bin"},
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, str]:
    if cases.machine() == PINNED["machine"]:
        return PINNED["digests"]
    return _reference_on_this_machine(tmp_path_factory.mktemp("guard"))


def test_every_case_is_pinned_and_the_cases_differ():
    assert set(PINNED["digests"]) == set(cases.CASES)
    assert len(set(PINNED["digests"].values())) == len(cases.CASES)  # no two cases collapse into one run


@pytest.mark.parametrize("name", sorted(cases.CASES))
def test_engine_bits_unchanged(name, reference):
    assert cases.run_case(name) == reference[name], f"{name}: the engine's states changed bits"
