"""``platoon bag info BAG``: topics, types, counts and duration, like ``ros2 bag info``."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("bag", help="inspect rosbag2 (MCAP) bags", description="Inspect rosbag2 (MCAP) bags.")
    bsub = p.add_subparsers(dest="bag_command", metavar="ACTION", parser_class=type(p))
    bsub.required = True
    info = bsub.add_parser("info", help="topics, types, message counts and duration of a bag")
    info.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    info.set_defaults(func=info_main)


def info_main(args) -> int:
    from platoon_ros.bag import bag_info, run_status

    info = bag_info(args.bag)
    status, reason = run_status(args.bag)
    print(f"Files:             {', '.join(str(f) for f in info.files) if info.files else info.path}")
    print(f"Bag size:          {info.size / 1024:.1f} KiB")
    print("Storage id:        mcap")
    print(f"Duration:          {info.duration_ns / 1e9:.3f}s")
    print(f"Start:             {info.start_ns / 1e9:.3f}")
    print(f"End:               {info.end_ns / 1e9:.3f}")
    print(f"Messages:          {info.message_count}")
    if not info.complete:
        print(f"Status:            TRUNCATED ({info.problem}: counted up to there)")
    if status:
        print(f"Run status:        {status}" + (f" ({reason})" if reason else ""))
    print(f"Topic information: ({len(info.topics)} topics, counts from the {info.source})")
    for t in info.topics:
        print(f"  Topic: {t.name} | Type: {t.msgtype} | Count: {t.count} | Serialization Format: cdr")
    return 0
