"""``platoon host``: serve this machine to ``platoon run --hosts`` (docs/guide/multi-host.md)."""

from __future__ import annotations


def add_parser(sub) -> None:
    import socket

    p = sub.add_parser(
        "host",
        help="serve this machine to 'platoon run --hosts': start vehicle processes on request",
        description="A ROS node on the domain (ROS_DOMAIN_ID) that starts, supervises and stops the vehicle "
        "processes of remote 'platoon run --hosts' runs, through the service /platoon_host/NAME.",
    )
    default = "".join(c if c.isalnum() else "_" for c in socket.gethostname()).lstrip("_0123456789") or "host"
    p.add_argument(
        "--name",
        default=default[:63],
        help="the host's name in 'platoon run --hosts' (default: this machine's host name, %(default)s)",
    )
    p.add_argument(
        "--launch-prefix",
        default="",
        metavar="CMD",
        help="wrap each vehicle process in CMD (split like a shell, never run by one), e.g. 'ip netns exec NS'",
    )
    p.add_argument(
        "--lease",
        type=float,
        default=15.0,
        metavar="S",
        help="stop a run's processes when its requester was not heard for S s, 1..600 (default: %(default)s)",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.cli import UsageError
    from platoon_ros.ros import host_agent

    if not 1.0 <= args.lease <= 600.0:
        raise UsageError(f"--lease {args.lease!r}: must be in 1..600 seconds")
    return host_agent.serve(args.name, args.launch_prefix, args.lease)
