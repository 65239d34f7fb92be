"""What ``platoon paper`` and ``platoon experiments`` share: their ``--out/--backend/--force``
flags, the ROS availability check, and the output tree with its manifest."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def add_output_args(p, command: str) -> None:
    """``--out DIR``, ``--backend`` and ``--force`` for a command that writes a manifest tree."""
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output directory (must be empty or absent); every file written is listed in DIR/.platoon-manifest.json",
    )
    p.add_argument(
        "--backend",
        choices=("inprocess", "ros"),
        default="inprocess",
        help="engine to run the scenarios on (default: %(default)s)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help=f"replace an earlier {command} run in DIR: remove exactly the files its manifest lists "
        "(anything else in DIR: refused, nothing removed)",
    )


def require_backend(backend: str) -> None:
    """Refuse ``--backend ros`` (usage error, exit 2) where the ROS 2 runtime cannot be imported."""
    from platoon_ros.cli import UsageError

    if backend == "ros":
        try:
            from platoon_ros.ros import launcher  # noqa: F401
        except ImportError:
            raise UsageError("--backend ros: the ROS 2 runtime (platoon_ros.ros.launcher) is not available") from None


@contextmanager
def output_tree(out: str, force: bool, command: str) -> Iterator[Path]:
    """The prepared output directory; its manifest is written on leaving, interrupted too, so that
    what was written so far stays replaceable by ``--force``."""
    from platoon_ros import outdir

    root = outdir.prepare_tree(out, force, command)
    try:
        yield root
    finally:
        outdir.write_manifest(root, command)
