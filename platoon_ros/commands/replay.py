"""``platoon replay BAG [--rate R] [--topics ...] [--loop] [--clock [HZ]] [--remap OLD:=NEW]
[--start-offset S]``: republish a bag (like ros2 bag play), pausable."""

from __future__ import annotations

from pathlib import Path

from platoon_ros.commands.options import add_domain_id_argument, check_domain_id, check_number


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="republish a bag's messages with their recorded timing (like ros2 bag play)",
        description="Publish every recorded message of BAG, as its serialized bytes, on the ROS 2 "
        "domain (ROS_DOMAIN_ID or --domain-id), with the recorded timing scaled by "
        "--rate. Space (when stdin is a terminal) or the services ~/pause, ~/resume and "
        "~/toggle_paused (std_srvs/srv/Trigger) pause and resume it.",
    )
    p.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    p.add_argument("--rate", type=float, default=1.0, metavar="R", help="speed factor (default: %(default)s)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics (default: all)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")
    p.add_argument(
        "--clock",
        nargs="?",
        type=float,
        const=40.0,
        metavar="HZ",
        help="publish /clock with the bag's time at HZ (default 40); a bag that has /clock has it replayed instead",
    )
    p.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="OLD:=NEW",
        help="publish the recorded topic OLD as NEW (repeatable)",
    )
    p.add_argument(
        "--start-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="start S seconds of bag time after the first message (default: %(default)s)",
    )
    p.add_argument(
        "--wait-subscribers",
        type=int,
        default=0,
        metavar="K",
        help="before publishing, wait (up to 30 s) until every topic has K subscribers (default: 0)",
    )
    add_domain_id_argument(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.bag import bag_info
    from platoon_ros.cli import UsageError

    check_number("--rate", args.rate)
    if args.wait_subscribers < 0:
        raise UsageError(f"--wait-subscribers {args.wait_subscribers}: must be >= 0")
    check_number("--clock", args.clock, "a rate in Hz")
    check_number("--start-offset", args.start_offset, zero=True)
    remap = {}
    for rule in args.remap:
        old, sep, new = rule.partition(":=")
        if not sep or not old.startswith("/") or not new.startswith("/") or old in remap:
            raise UsageError(f"--remap {rule!r}: must be /OLD:=/NEW, each OLD once")
        remap[old] = new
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
            clock_hz=args.clock,
            remap=remap,
            start_offset=args.start_offset,
            wait_subscribers=args.wait_subscribers,
        ),
        args.domain_id,
    )
