"""``platoon record --out DIR [--topics T ...]``: record a live ROS 2 domain to a rosbag2 (MCAP) bag."""

from __future__ import annotations

import math
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record topics of a live ROS 2 domain to a bag (like ros2 bag record)",
        description="Record every topic of the ROS 2 domain (or the chosen ones) to a rosbag2 "
        "directory with an MCAP file, as serialized bytes, discovering new topics "
        "while running. SIGINT/SIGTERM finalize the bag; a hard kill leaves every "
        "complete chunk readable. The domain is ROS_DOMAIN_ID (or --domain-id).",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="bag directory to create (absent or empty)")
    p.add_argument(
        "--topics",
        nargs="+",
        metavar="TOPIC",
        help="record only these topics (default: all but /rosout and /parameter_events)",
    )
    p.add_argument(
        "--compression",
        choices=("none", "zstd", "lz4"),
        default="none",
        help="MCAP chunk compression (default: %(default)s)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until a signal)")
    p.add_argument(
        "--flush-period",
        type=float,
        default=0.5,
        metavar="S",
        help="close the open chunk and flush to disk every S seconds (default: %(default)s)",
    )
    p.add_argument("--domain-id", type=int, metavar="ID", help="ROS domain (default: $ROS_DOMAIN_ID)")
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.cli import UsageError
    from platoon_ros.commands.analyze import check_domain_id
    from platoon_ros.commands.run import prepare_out

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration {args.duration!r}: must be a number > 0")
    if not (math.isfinite(args.flush_period) and args.flush_period > 0):
        raise UsageError(f"--flush-period {args.flush_period!r}: must be a number > 0")
    check_domain_id(args.domain_id)
    for t in args.topics or ():
        if not t.startswith("/"):
            raise UsageError(f"--topics {t!r}: a topic name starts with '/'")
    out = prepare_out(args.out, force=False)
    from platoon_ros.ros.recorder import RecorderOptions, record

    options = RecorderOptions(
        out=Path(out),
        topics=args.topics,
        compression=None if args.compression == "none" else args.compression,
        duration=args.duration,
        flush_period=args.flush_period,
    )
    return record(options, args.domain_id)
