"""The launcher's options checked before anything starts (``platoon run``/``demo``/``paper`` and the
Python API call :func:`validate` and :func:`validate_faults` before ``--out`` is touched)."""

from __future__ import annotations

from platoon_ros.errors import InputError, show_ids
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import domain as domains
from platoon_ros.ros.interface import namespace_of, namespace_problem


class LaunchError(InputError):
    """A bad launcher argument; ``str(err)`` is one line (exit status 2)."""


# A run starts at most this many vehicle processes (docs/reference/input-limits.md).
MAX_PROCESSES = 128


def validate(
    *,
    vehicles_per_process: int,
    domain_id: int | None,
    time_mode: str | None,
    step_timeout: float,
    start_hold: float,
    supervise: bool = False,
    observers: int = 0,
    count: int | None = None,
    namespace: str | None = None,
    clock: bool = True,
    hosts: list[str] | dict[str, list[int]] | None = None,
    launch_prefix: str = "",
) -> None:
    """The launcher's options checked (``count``: the scenario's vehicles.count, for the limits)."""
    from platoon_ros.scenario import MAX_VEHICLES, TIME_MODES

    validate_remote(hosts, launch_prefix, supervise)

    if isinstance(vehicles_per_process, bool) or not isinstance(vehicles_per_process, int) or vehicles_per_process < 1:
        raise LaunchError(f"--vehicles-per-process {vehicles_per_process!r}: must be an integer >= 1")
    if count is not None:
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_VEHICLES:
            raise LaunchError(f"vehicles.count = {count!r}: must be a whole number in 1..{MAX_VEHICLES}")
        processes = -(-count // vehicles_per_process)
        if processes > MAX_PROCESSES:
            need = -(-count // MAX_PROCESSES)
            raise LaunchError(
                f"--vehicles-per-process {vehicles_per_process}: {count} vehicles would need "
                f"{processes} vehicle processes, over the limit of {MAX_PROCESSES} (raise "
                f"--vehicles-per-process to at least {need})"
            )
    try:
        domains.requested(domain_id)  # --domain-id, else an exported ROS_DOMAIN_ID
    except ValueError as err:
        raise LaunchError(str(err)) from None
    validate_namespace(namespace)
    if time_mode is not None and time_mode not in TIME_MODES:
        raise LaunchError(f"--time-mode {time_mode!r}: must be one of {', '.join(TIME_MODES)}")
    from platoon_ros.ros.world.parameters import RANGES  # the world's descriptors refuse the same

    if not step_timeout > 0:
        raise LaunchError(f"--step-timeout {step_timeout!r}: must be > 0 seconds")
    if not start_hold >= 0:
        raise LaunchError(f"--hold-start {start_hold!r}: must be >= 0 seconds")
    if isinstance(observers, bool) or not isinstance(observers, int) or observers < 0:
        raise LaunchError(f"--wait-observers {observers!r}: must be an integer >= 0")
    for flag, name, value in (
        ("--step-timeout", "step_timeout", step_timeout),
        ("--hold-start", "start_hold", start_hold),
        ("--wait-observers", "observers", observers),
    ):
        lo, hi = RANGES[name]
        if not lo <= value <= hi:
            raise LaunchError(f"{flag} {value!r}: must be in {lo!r}..{hi!r}")


def vehicle_groups(count: int, per_process: int) -> list[list[int]]:
    ids = list(range(1, count + 1))
    return [ids[n : n + per_process] for n in range(0, count, per_process)]


def validate_remote(hosts, launch_prefix: str, supervise: bool) -> list[str]:
    """``--hosts`` with the options it allows; ``--launch-prefix`` split like a shell."""
    import shlex

    if hosts and supervise:
        raise LaunchError("--supervise restarts local vehicle processes only: not with --hosts")
    try:
        return shlex.split(launch_prefix or "")
    except ValueError as err:
        raise LaunchError(f"--launch-prefix {launch_prefix!r}: {err}") from None


def validate_namespace(namespace: str | None) -> str:
    """``--namespace`` as an absolute ROS namespace ("/" for none); LaunchError if ROS would refuse it."""
    if problem := namespace_problem(namespace or ""):
        raise LaunchError(f"--namespace: {problem}")
    return namespace_of(namespace or "")


def validate_faults(scenario: Scenario, vehicles_per_process: int) -> None:
    """A kill_vehicle fault kills one process: refused if that process hosts other vehicles too."""
    kills = [f.vehicle for f in scenario.faults if f.kind == "kill_vehicle"]
    if kills and vehicles_per_process > 1:
        ids = next(g for g in vehicle_groups(scenario.vehicles.count, vehicles_per_process) if kills[0] in g)
        raise LaunchError(
            f"faults: kill_vehicle of vehicle {kills[0]} would kill vehicles {show_ids(ids)} (one process): "
            f"use --vehicles-per-process 1"
        )
