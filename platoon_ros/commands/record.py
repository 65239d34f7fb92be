"""``platoon record --out DIR [-a | TOPIC ... | --regex RE] [--exclude RE]``: record a live ROS 2 domain
to a rosbag2 (MCAP) bag, like ``ros2 bag record``."""

from __future__ import annotations

import re
from pathlib import Path

from platoon_ros.commands.options import (
    add_compression_argument,
    add_domain_id_argument,
    check_domain_id,
    check_number,
    prepare_out,
)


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
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="record these topics (and those --regex matches)")
    p.add_argument(
        "--topics",
        dest="topics_option",
        nargs="+",
        metavar="TOPIC",
        help="the same as positional TOPICs (the older spelling)",
    )
    p.add_argument(
        "-a",
        "--all",
        action="store_true",
        help="record every topic but /rosout and /parameter_events (the default when no TOPIC or --regex is given)",
    )
    p.add_argument("-e", "--regex", metavar="RE", help="also record the topics this regular expression matches")
    p.add_argument("-x", "--exclude", metavar="RE", help="leave out the topics this regular expression matches")
    p.add_argument(
        "--max-bag-size",
        type=int,
        metavar="BYTES",
        help="split: start a new .mcap file once the open one has BYTES (in whole chunks)",
    )
    p.add_argument(
        "--max-bag-duration",
        type=float,
        metavar="S",
        help="split: start a new .mcap file when the open one spans S seconds of log time",
    )
    p.add_argument(
        "--wall-time",
        action="store_true",
        help="stamp messages with their receive time even when /clock is published (default: sim time then)",
    )
    add_compression_argument(p)
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until a signal)")
    p.add_argument(
        "--flush-period",
        type=float,
        default=0.5,
        metavar="S",
        help="close the open chunk and flush to disk every S seconds (default: %(default)s)",
    )
    add_domain_id_argument(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.cli import UsageError

    check_number("--duration", args.duration)
    check_number("--flush-period", args.flush_period)
    check_domain_id(args.domain_id)
    topics = list(args.topics or ()) + list(args.topics_option or ())
    for t in topics:
        if not t.startswith("/"):
            raise UsageError(f"topic {t!r}: a topic name starts with '/'")
    if args.all and (topics or args.regex):
        raise UsageError("-a records every topic: give it without TOPIC or --regex")
    for flag, pattern in (("--regex", args.regex), ("--exclude", args.exclude)):
        if pattern is not None:
            try:
                re.compile(pattern)
            except re.error as err:
                raise UsageError(f"{flag} {pattern!r}: not a regular expression ({err})") from None
    if args.max_bag_size is not None and args.max_bag_size <= 0:
        raise UsageError(f"--max-bag-size {args.max_bag_size}: must be an integer > 0")
    check_number("--max-bag-duration", args.max_bag_duration)
    out = prepare_out(args.out, force=False)
    from platoon_ros.ros.recorder import RecorderOptions, record

    options = RecorderOptions(
        out=Path(out),
        topics=topics or None,
        regex=args.regex,
        exclude=args.exclude,
        max_bytes=args.max_bag_size,
        max_duration=args.max_bag_duration,
        wall_time=args.wall_time,
        compression=None if args.compression == "none" else args.compression,
        duration=args.duration,
        flush_period=args.flush_period,
    )
    return record(options, args.domain_id)
