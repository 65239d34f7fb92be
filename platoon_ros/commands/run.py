"""``platoon run``: one scenario, on the in-process engine or the ROS 2 graph, recorded to a bag."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # only for the annotations: the command imports its modules in main
    from platoon_ros.model.spec import Scenario

from platoon_ros.commands.options import add_compression_argument, add_scenario_arguments, check_number, prepare_out

BACKENDS = ("inprocess", "ros")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run one scenario and record it to a rosbag2 (MCAP) bag",
        description="Run SCENARIO.yaml and record it to a rosbag2 directory with an MCAP file.",
    )
    add_scenario_arguments(p, "model.a=1.6 (repeatable; value is YAML)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulate S seconds: shorthand for --set simulation.duration=S (after every --set)",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="ros",
        help="inprocess: numpy reference engine; ros: one ROS 2 node per vehicle (default: %(default)s)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="bag directory to create")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the bag in DIR: remove its metadata.yaml and the files it names "
        "(anything else in DIR: refused, nothing removed)",
    )
    add_compression_argument(p)
    p.add_argument(
        "--sumo-gui",
        action="store_true",
        help="world.engine sumo: show the run in sumo-gui (through TraCI; needs a display)",
    )
    add_launcher_arguments(p)
    add_host_arguments(p)
    from platoon_ros.live import add_arguments as add_live_arguments

    add_live_arguments(p)  # --foxglove [PORT]: the live view
    p.set_defaults(func=main)


def add_launcher_arguments(p) -> None:
    """The ``--backend ros`` launcher's options (README "The ROS 2 runtime")."""
    g = p.add_argument_group("ROS backend")
    g.add_argument(
        "--vehicles-per-process",
        type=int,
        default=1,
        metavar="K",
        help="host K vehicle nodes in each vehicle process (default: %(default)s, one per vehicle)",
    )
    g.add_argument(
        "--domain-id",
        type=int,
        default=None,
        metavar="ID",
        help="ROS_DOMAIN_ID to use, 0..101 (default: an exported ROS_DOMAIN_ID, else a free one; "
        "either is locked for the run, and refused if another run holds it)",
    )
    g.add_argument(
        "--namespace",
        default=None,
        metavar="NAME",
        help="run the whole platoon, world included, under the ROS namespace /NAME "
        "(its topics: /NAME/world/states, /NAME/vehicle_<i>/cmd ...; /clock stays global)",
    )
    g.add_argument(
        "--no-clock",
        action="store_true",
        help="the world does not publish /clock: for every platoon but one that share a domain",
    )
    g.add_argument(
        "--time-mode",
        choices=("lockstep", "realtime"),
        default=None,
        help="lockstep or realtime (default: the scenario's simulation.time_mode)",
    )
    g.add_argument(
        "--step-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="lockstep: a vehicle whose command takes longer than S s falls under safety.timeout_policy "
        "(default: %(default)s)",
    )
    g.add_argument(
        "--supervise", action="store_true", help="restart a vehicle process that dies (by a signal); it rejoins the run"
    )
    g.add_argument(
        "--hold-start",
        type=float,
        default=0.0,
        metavar="S",
        help="hold S s between a complete graph and step 0, e.g. to inspect it (default: %(default)s)",
    )
    g.add_argument(
        "--wait-observers",
        type=int,
        default=0,
        metavar="K",
        help="step 0 waits until /world/states and /world/scenario each have K readers "
        "beside the run, e.g. a 'platoon record' or 'platoon analyze --live' started on its domain "
        "(default: %(default)s)",
    )
    g.add_argument("--no-progress", action="store_true", help="do not print progress while the run goes")


def add_host_arguments(p) -> None:
    """Multi-host placement (docs/guide/multi-host.md)."""
    g = p.add_argument_group("multi-host (ROS backend)")
    h = g.add_mutually_exclusive_group()
    h.add_argument(
        "--hosts",
        metavar="A,B,...",
        help="start the vehicle processes on these 'platoon host' agents (round robin); the world runs here",
    )
    h.add_argument(
        "--hosts-file", metavar="FILE", help="YAML mapping host name -> the vehicle ids it runs, e.g. 'car1: [1, 2]'"
    )
    g.add_argument(
        "--launch-prefix",
        default="",
        metavar="CMD",
        help="wrap each process started here in CMD (split like a shell), e.g. 'ip netns exec NS'; "
        "an agent's own --launch-prefix wraps its processes",
    )


def host_options(args, count: int) -> dict:
    """--hosts / --hosts-file / --launch-prefix as launcher.run's ``hosts`` and ``launch_prefix``."""
    from platoon_ros.ros import hosts

    placed: Any = None  # parse_hosts: a list of hosts; a hosts file: host -> vehicle ids
    if getattr(args, "hosts", None) is not None:
        placed = hosts.parse_hosts(args.hosts)
    elif getattr(args, "hosts_file", None) is not None:
        placed = hosts.read_hosts_file(args.hosts_file, count)
    return {"hosts": placed, "launch_prefix": getattr(args, "launch_prefix", "")}


def main(args) -> int:

    from platoon_ros.scenario import load_scenario

    overrides = list(args.overrides)
    if args.duration is not None:  # beyond this, the scenario's own checks (the step limit) name the key
        check_number("--duration", args.duration, "a number of seconds", note=" (simulation.duration)")
        overrides.append(f"simulation.duration={args.duration!r}")
    if getattr(args, "sumo_gui", False):
        from platoon_ros.sumo.binaries import check_display

        check_display()  # one line where there is no display, before anything runs
        overrides.append("world.gui=true")
    scenario = load_scenario(args.scenario, overrides)
    from platoon_ros.sumo.binaries import preflight

    preflight(scenario)  # world.engine sumo: its programs are there, before --out is touched
    compression = None if args.compression == "none" else args.compression
    if args.backend == "ros":
        from platoon_ros.ros import launcher

        options = dict(
            vehicles_per_process=args.vehicles_per_process,
            domain_id=args.domain_id,
            time_mode=args.time_mode,
            step_timeout=args.step_timeout,
            start_hold=args.hold_start,
            supervise=args.supervise,
            observers=args.wait_observers,
            namespace=args.namespace,
            clock=not args.no_clock,
        )
        options.update(host_options(args, scenario.vehicles.count))
        # LaunchError is an InputError: one line, exit status 2
        launcher.validate(**options, count=scenario.vehicles.count)  # before --out is touched
        launcher.validate_faults(scenario, args.vehicles_per_process)
        out = prepare_out(args.out, args.force)
        if args.foxglove is not None:
            from platoon_ros import live
            from platoon_ros.ros.foxglove_bridge import BridgeThread

            return live.run_ros(scenario, out, compression, options, args, launcher, BridgeThread)
        from platoon_ros.runs import run_scenario

        return run_scenario(
            scenario, out, "ros", compression=compression, progress=not args.no_progress, **options
        ).exit_status
    out = prepare_out(args.out, args.force)
    if args.foxglove is not None:
        from platoon_ros import live

        return live.run_inprocess(scenario, out, compression, args)
    return run_inprocess(scenario, out, compression)


def run_inprocess(scenario: Scenario, out: Path, compression: str | None) -> int:
    from platoon_ros.runs import run_scenario

    t0 = time.perf_counter()
    outcome = run_scenario(scenario, None, "inprocess")
    t1 = time.perf_counter()
    result = outcome.result
    from platoon_ros import bag

    bag.write_run(result, out, compression)
    t2 = time.perf_counter()
    steps = scenario.steps
    n = scenario.vehicles.count
    print(
        f"run {scenario.name}: {scenario.model.type} on the {scenario.road.type} road, "
        f"N={n}, {steps} steps of {scenario.simulation.dt} s (backend inprocess)"
    )
    print(
        f"  simulated in {t1 - t0:.3f} s, bag written in {t2 - t1:.3f} s; {len(result.collisions)} collision event(s)"
    )
    print(f"  bag: {out}")
    return 0
