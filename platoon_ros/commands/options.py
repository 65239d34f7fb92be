"""What several subcommands share: their common flags (SCENARIO.yaml with --set, --compression,
--domain-id), the checks of a numeric flag and of a domain id, and the bag directory of --out."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

DOMAIN_ID_HELP = "ROS domain (default: $ROS_DOMAIN_ID)"


def add_scenario_arguments(p: Any, example: str) -> None:
    """SCENARIO.yaml and the repeatable ``--set dotted.key=value``; ``example`` ends the --set help."""
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="scenario file (see config/)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="dotted.key=value",
        help=f"override a scenario key, e.g. --set {example}",
    )


def add_compression_argument(p: Any) -> None:
    p.add_argument(
        "--compression",
        choices=("none", "zstd", "lz4"),
        default="none",
        help="MCAP chunk compression (default: %(default)s)",
    )


def add_domain_id_argument(p: Any, help: str = DOMAIN_ID_HELP) -> None:
    p.add_argument("--domain-id", type=int, metavar="ID", help=help)


def check_number(flag: str, value: float | None, what: str = "a number", *, zero: bool = False, note: str = "") -> None:
    """UsageError "FLAG VALUE: must be WHAT > 0NOTE" (">= 0" with ``zero``) unless ``value`` is None
    or a finite number in that range."""
    if value is None or (math.isfinite(value) and (value >= 0 if zero else value > 0)):
        return
    from platoon_ros.cli import UsageError

    raise UsageError(f"{flag} {value!r}: must be {what} {'>=' if zero else '>'} 0{note}")


def check_domain_id(domain_id: int | None) -> None:
    """UsageError unless ``domain_id`` is None or a ROS domain id the runtime accepts."""
    from platoon_ros.cli import UsageError
    from platoon_ros.ros.domain import validate_domain_id

    if domain_id is not None:
        try:
            validate_domain_id(domain_id)
        except ValueError as err:
            raise UsageError(str(err)) from None


def prepare_out(out: str, force: bool) -> Path:
    """``--out`` checked and writable: absent or empty, or (with ``force``) a bag this tool wrote,
    whose files alone are removed (:func:`platoon_ros.outdir.prepare_bag_dir`)."""
    from platoon_ros.outdir import prepare_bag_dir

    return prepare_bag_dir(out, force)
