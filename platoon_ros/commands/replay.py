"""``platoon replay BAG [--rate R] [--topics ...] [--loop] [--clock]``: republish a bag (like ros2 bag play)."""

from __future__ import annotations

import math
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="republish a bag's messages with their recorded timing (like ros2 bag play)",
        description="Publish every recorded message of BAG, as its serialized bytes, on the ROS 2 "
        "domain (ROS_DOMAIN_ID or --domain-id), with the recorded timing scaled by "
        "--rate.",
    )
    p.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    p.add_argument("--rate", type=float, default=1.0, metavar="R", help="speed factor (default: %(default)s)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics (default: all)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")
    p.add_argument("--clock", action="store_true", help="publish /clock with the recorded time")
    p.add_argument(
        "--wait-subscribers",
        type=int,
        default=0,
        metavar="K",
        help="before publishing, wait (up to 30 s) until every topic has K subscribers (default: 0)",
    )
    p.add_argument("--domain-id", type=int, metavar="ID", help="ROS domain (default: $ROS_DOMAIN_ID)")
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.bag import bag_info
    from platoon_ros.cli import UsageError
    from platoon_ros.commands.analyze import check_domain_id

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise UsageError(f"--rate {args.rate!r}: must be a number > 0")
    if args.wait_subscribers < 0:
        raise UsageError(f"--wait-subscribers {args.wait_subscribers}: must be >= 0")
    check_domain_id(args.domain_id)
    info = bag_info(args.bag)  # a clear error for a missing or unreadable bag, before ROS starts
    if info.message_count == 0:
        raise UsageError(f"bag {args.bag!r}: has no messages")
    from platoon_ros.ros.replay import ReplayOptions, replay

    return replay(
        ReplayOptions(
            bag=Path(args.bag),
            rate=args.rate,
            topics=args.topics,
            loop=args.loop,
            clock=args.clock,
            wait_subscribers=args.wait_subscribers,
        ),
        args.domain_id,
    )
