"""The world node's ROS parameters: names, defaults, descriptors with ranges, and the two that
act at run time (``step_timeout``) or are checked against the mode (``use_sim_time``)."""

from __future__ import annotations

PARAMETERS = {
    # name: (default, description, read_only)
    "scenario_file": ("", "scenario YAML to run (the launcher passes the resolved one)", True),
    "bag_dir": ("", "record the run to this rosbag2 directory (must not exist or be empty); empty: no bag", True),
    "compression": ("none", "MCAP chunk compression: none, zstd or lz4", True),
    "time_mode": ("", "lockstep or realtime; empty: the scenario's simulation.time_mode", True),
    "step_timeout": (
        5.0,
        "lockstep: seconds to wait for a vehicle's command before it falls under safety.timeout_policy; "
        "a new value applies from the next step",
        False,
    ),
    "graph_timeout": (60.0, "seconds to wait for every vehicle's subscriptions to match before step 0", True),
    "start_hold": (0.0, "seconds to hold between a complete graph and step 0 (for introspection)", True),
    "observers": (
        0,
        "step 0 also waits (up to graph_timeout) until world/states and world/scenario each "
        "have this many readers that are not vehicles (a live view, a recorder, a live analysis)",
        True,
    ),
    "publish_clock": (
        True,
        "publish /clock (sim time); false for every platoon but one that share a domain: /clock is global",
        True,
    ),
    "progress": (True, "print progress (simulated time, steps/s, real-time factor) on stderr", True),
    "summary_file": ("", "write the run summary as JSON here at the end", True),
    "supervised": (
        False,
        "the launcher restarts dead vehicle processes (--supervise): in lockstep, wait "
        "(up to graph_timeout) for a dead process's restart before the next step",
        True,
    ),
    "pids_file": (
        "",
        "JSON {vehicle id: pid} (the launcher writes it): kill_vehicle faults kill these "
        "processes and a dead one is noticed at once; re-read when a vehicle is dead",
        True,
    ),
    "stop_reason_file": (
        "",
        "the launcher writes here, before its SIGINT, why it stops the run (a vehicle "
        "process failed): the run then ends 'failed' with that reason, not 'interrupted'",
        True,
    ),
}

# The numeric parameters' ranges (inclusive), carried by their descriptors: rclpy refuses a value
# outside them, at start-up (-p) and from a parameter client alike.
RANGES: dict[str, tuple[float, float]] = {
    "step_timeout": (0.001, 3600.0),
    "graph_timeout": (0.1, 86400.0),
    "start_hold": (0.0, 3600.0),
    "observers": (0, 64),
}


def descriptor(name: str, description: str, read_only: bool, default):
    """A ParameterDescriptor with the parameter's range (RANGES) if it has one."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(description=description, read_only=read_only)
    if name in RANGES:
        lo, hi = RANGES[name]
        if isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        else:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def declare_parameters(node) -> dict:
    out = {}
    for name, (default, description, read_only) in PARAMETERS.items():
        node.declare_parameter(name, default, descriptor(name, description, read_only, default))
        out[name] = node.get_parameter(name).value
    return out


def follow_parameters(node, world) -> None:
    """A ``step_timeout`` set while the run goes (``ros2 param set``-style, within its range)
    applies from the next step."""

    def applied(params) -> None:
        for p in params:
            if p.name == "step_timeout":
                world.step_timeout = float(p.value)

    node.add_post_set_parameters_callback(applied)
