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
    from platoon_ros.bag import BagError, iter_raw, mcap_file

    counts: dict[str, list] = {}
    first = last = None
    path = mcap_file(args.bag)
    for topic, msgtype, t, _data in iter_raw(args.bag):
        entry = counts.setdefault(topic, [msgtype, 0])
        entry[1] += 1
        first = t if first is None else min(first, t)
        last = t if last is None else max(last, t)
    complete = iter_raw.last_complete
    if not counts and not complete:
        raise BagError(f"bag {args.bag!r}: no readable messages")
    total = sum(c for _, c in counts.values())
    duration = ((last or 0) - (first or 0)) / 1e9
    print(f"Files:             {path}")
    print(f"Bag size:          {path.stat().st_size / 1024:.1f} KiB")
    print("Storage id:        mcap")
    print(f"Duration:          {duration:.3f}s")
    print(f"Start:             {(first or 0) / 1e9:.3f}")
    print(f"Messages:          {total}")
    if not complete:
        print("Status:            TRUNCATED (summary missing; complete chunks read)")
    print("Topic information:")
    for topic, (msgtype, count) in counts.items():
        print(f"  Topic: {topic} | Type: {msgtype} | Count: {count} | Serialization Format: cdr")
    return 0
