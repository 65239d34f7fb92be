"""The Python API for experiment scripts: load, run, read, analyse, judge stability.

Every function here is what a ``platoon`` command does, minus the printing (``sweep``: ``platoon sweep``)::

    from platoon_ros import api

    s = api.load_scenario("config/ring_povm.yaml", {"model.a": 1.2})
    run = api.run(s)  # in process; api.run(s, backend="ros", out="runs/x") starts the ROS graph
    api.analyze(run)["growth_rate_per_s"]  # the number `platoon analyze --json` prints
    api.stability(s)["continuous"]["max_real_part"]  # the number `platoon stability --json` prints

Bad input raises a ``platoon_ros.errors.InputError`` with a one-line message (what the CLI prints);
any other failure a ``PlatoonError``. Guide: docs/guide/python-api.md.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model.spec import Scenario
from platoon_ros.untrusted import show

# exit statuses of `platoon run` (runs.RunOutcome.exit_status) by name
# the ROS launcher's options and their defaults (ros.launcher.run; progress is off by default here)
ROS_OPTIONS = {
    "vehicles_per_process": 1,
    "domain_id": None,
    "time_mode": None,
    "step_timeout": None,
    "start_hold": 0.0,
    "supervise": False,
    "observers": 0,
}
STATUS_OF_EXIT = {0: "ok", 1: "failed", 2: "bad_input", 3: "faults", 130: "interrupted"}


@dataclass(frozen=True)
class Run:
    """One run's arrays and how it ended.

    ``time`` has shape (states,); ``position``, ``velocity``, ``acceleration`` and ``headway`` have
    shape (states, N), column k being vehicle k + 1 (N the leader). ``headway[:, k]`` is the gap to
    the vehicle ahead, front to front (NaN for the open road's leader). ``acceleration[j]`` is the
    command applied from state j to j + 1. ``status`` is ``ok``, or the bag's ``custom_data.status``
    (``failed``, ``interrupted``, ...), with ``reason``; ``complete`` is False for a run cut short.
    ``bag`` is the bag directory (None when the run was not kept); ``events`` the bag's
    ``/world/events`` as dicts (empty for an in-process run without a bag).
    """

    scenario: Scenario
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    headway: np.ndarray
    status: str = "ok"
    reason: str = ""
    complete: bool = True
    exit_status: int = 0
    backend: str = "bag"
    bag: Path | None = None
    events: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def count(self) -> int:
        """N, the number of vehicles."""
        return int(self.position.shape[1])

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.complete


def load_scenario(
    path_or_mapping: str | Path | Mapping[str, Any] | Scenario, overrides: Mapping[str, Any] | list[str] | None = None
) -> Scenario:
    """The resolved scenario (every key filled in and validated), as ``platoon run`` uses it.

    Arguments: a scenario YAML file, a mapping of scenario keys (a resolved one, ``to_dict()``, is
    accepted again unchanged) or a typed scenario; ``overrides`` either ``["model.a=1.2", ...]``
    (``--set`` syntax, the value parsed as YAML) or ``{"model.a": 1.2, ...}``.
    Returns the typed scenario (``model.spec.Scenario``: ``s.model.params["a"]``, ``s.simulation.dt``;
    ``s.to_dict()`` is the mapping of docs/reference/scenario-schema.md).
    Raises ``ScenarioError`` (an ``InputError``) for a file that cannot be read, an unknown key or a
    bad value.
    """
    from platoon_ros import scenario as sc

    items = _override_items(overrides)
    if isinstance(path_or_mapping, Scenario):
        if not items:
            return path_or_mapping
        path_or_mapping = path_or_mapping.to_dict()
    if isinstance(path_or_mapping, Mapping):
        return sc.resolve(dict(path_or_mapping), items)
    if not isinstance(path_or_mapping, (str, Path)):
        raise InputError(f"scenario {show(path_or_mapping)}: give a file path or a mapping of scenario keys")
    return sc.load_scenario(path_or_mapping, items)


def _override_items(overrides) -> list[str]:
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        out = []
        for key, value in overrides.items():
            if not isinstance(key, str) or not key:
                raise InputError(f"override key {show(key)}: must be a dotted scenario key such as model.a")
            try:
                out.append(f"{key}={json.dumps(value, allow_nan=False)}")  # JSON is YAML
            except (TypeError, ValueError):
                raise InputError(f"override {key}: {show(value)} is not a plain finite value") from None
        return out
    if isinstance(overrides, (str, bytes)) or not all(isinstance(x, str) for x in overrides):
        raise InputError(f"overrides {show(overrides)}: give a list of 'dotted.key=value' strings or a mapping")
    return list(overrides)


def run(
    scenario: str | Path | Mapping[str, Any] | Scenario,
    backend: str = "inprocess",
    out: str | Path | None = None,
    *,
    compression: str | None = None,
    force: bool = False,
    **options: Any,
) -> Run:
    """Run a scenario and return its arrays and status (``platoon run``).

    Arguments: ``scenario`` from :func:`load_scenario` (a path or mapping is loaded first);
    ``backend`` ``"inprocess"`` (the numpy engine) or ``"ros"`` (a world process and vehicle
    processes on a leased loopback DDS domain); ``out`` a bag directory to keep (must not exist or be
    empty, or with ``force`` a bag this tool wrote, as ``--force``), None: the in-process run writes
    none, the ROS run records into a temporary directory removed afterwards; ``compression``
    ``None``, ``"zstd"`` or ``"lz4"``; ``options`` the ROS
    launcher's (``domain_id``, ``vehicles_per_process``, ``time_mode``, ``step_timeout``,
    ``start_hold``, ``supervise``, ``observers``, ``progress``; none for ``inprocess``).
    Returns a :class:`Run`. A ROS run that fails or is interrupted still returns what the bag holds,
    with ``status``/``exit_status`` saying so.
    Raises ``InputError`` for a bad scenario, backend, option or ``out``; ``PlatoonError`` when no
    ROS domain is free or the bag cannot be written or read.
    """
    from platoon_ros.runs import BACKENDS, run_scenario

    if backend not in BACKENDS:  # before out is touched
        raise InputError(f"backend {show(backend)}: must be one of {', '.join(BACKENDS)}")
    s = load_scenario(scenario)
    if backend == "ros":
        from platoon_ros.ros import launcher

        unknown = sorted(set(options) - set(ROS_OPTIONS) - {"progress"})
        if unknown:
            raise InputError(f"backend ros: unknown option(s) {', '.join(unknown)}; known: {', '.join(ROS_OPTIONS)}")
        options.setdefault("progress", False)
        checked: dict[str, Any] = {**ROS_OPTIONS, "step_timeout": launcher.DEFAULT_STEP_TIMEOUT}
        checked.update((k, v) for k, v in options.items() if k in ROS_OPTIONS)
        launcher.validate(**checked, count=s.vehicles.count)
        launcher.validate_faults(s, checked["vehicles_per_process"])
    keep = out is not None
    if out is not None:
        from platoon_ros.outdir import prepare_bag_dir

        out = prepare_bag_dir(out, force, flag="out")
    tmp = None
    if backend == "ros" and not keep:
        tmp = Path(tempfile.mkdtemp(prefix="platoon_api_"))
        out = tmp / "bag"
    try:
        outcome = run_scenario(s, out, backend, compression=compression, **options)
        if outcome.result is not None:
            r = outcome.result.run(0)
            return _from_arrays(s, r.time, r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0], outcome, keep)
        assert outcome.bag is not None  # a ROS run always records (run_scenario refuses out None)
        try:
            got = read_run(outcome.bag)
        except PlatoonError as err:
            if outcome.exit_status == 0:
                raise
            name = STATUS_OF_EXIT.get(outcome.exit_status, "failed")
            error = InputError if outcome.exit_status == 2 else PlatoonError
            raise error(
                f"backend ros: the run ended {name} (exit status {outcome.exit_status}), no run to read: {err}"
            ) from None
        status = got.status
        if outcome.exit_status != 0 and status == "ok":
            status = STATUS_OF_EXIT.get(outcome.exit_status, "failed")
        return _replace(got, status, outcome, backend, keep)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)  # only the directory this call made


def _replace(got: Run, status: str, outcome, backend: str, keep: bool) -> Run:
    from dataclasses import replace

    return replace(
        got,
        status=status,
        exit_status=outcome.exit_status,
        backend=backend,
        bag=got.bag if keep else None,
        wall_time_s=outcome.wall_time_s,
    )


def _from_arrays(s: Scenario, time, position, velocity, acceleration, outcome, keep: bool) -> Run:
    from platoon_ros.model.platoon import headways

    position = np.asarray(position, dtype=float)
    # the time a bag holds (integer stamps / 1e9), so a run and its bag read back are equal bits
    dt_ns = int(round(s.simulation.dt * 1e9))
    return Run(
        scenario=s,
        time=(np.arange(len(time), dtype=np.int64) * dt_ns) / 1e9,
        position=position,
        velocity=np.asarray(velocity, dtype=float),
        acceleration=np.asarray(acceleration, dtype=float),
        headway=headways(position, s.road.length if s.road.ring else None),
        exit_status=outcome.exit_status,
        backend=outcome.backend,
        bag=outcome.bag if keep else None,
        wall_time_s=outcome.wall_time_s,
    )


def read_run(bag: str | Path) -> Run:
    """A recorded run read back from its bag (a bag directory or its .mcap file).

    Returns a :class:`Run` (``backend`` ``"bag"``): the scenario from ``/world/scenario``, the
    arrays from ``/world/states``, the events, the status from the bag's metadata. A bag cut short
    gives the consecutive states read (``complete`` False), never a run with a hole.
    Raises ``BagError`` (an ``InputError``) for a path that is not a readable run bag.
    """
    from platoon_ros import bag as bags
    from platoon_ros.model.platoon import headways

    rec = bags.read_run(bag)
    status, reason = bags.run_status(bag)
    s = rec.scenario
    return Run(
        scenario=s,
        time=rec.time,
        position=rec.position,
        velocity=rec.velocity,
        acceleration=rec.acceleration,
        headway=headways(rec.position, s.road.length if s.road.ring else None),
        status=status or "ok",
        reason=reason,
        complete=bool(rec.complete),
        bag=Path(bag),
        events=list(rec.events),
    )


def analyze(run: Run | str | Path, transient: float | None = None, epsilon: float | None = None) -> dict:
    """The run's metrics, the numbers ``platoon analyze --json`` prints (docs/reference/metrics.md).

    Arguments: a :class:`Run` or a bag path; ``transient`` (s, default 10) and ``epsilon`` (m,
    default 0.1) as ``--transient``/``--epsilon``.
    Returns a dict of plain values (a non-finite or undefined metric is None where the CLI prints
    null), with ``bag`` (or None), ``complete``, ``status`` and ``reason``.
    Raises ``InputError`` for a bad ``transient``/``epsilon`` or an unreadable bag.
    """
    import math

    from platoon_ros import analysis

    transient = analysis.DEFAULT_TRANSIENT if transient is None else transient
    epsilon = analysis.DEFAULT_EPSILON if epsilon is None else epsilon
    if not (isinstance(transient, (int, float)) and math.isfinite(transient) and transient >= 0):
        raise InputError(f"transient {show(transient)}: must be a number >= 0")
    if not (isinstance(epsilon, (int, float)) and math.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"epsilon {show(epsilon)}: must be a number > 0")
    if not isinstance(run, Run):
        run = read_run(run)
    s = analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration)
    m = {
        "bag": None if run.bag is None else str(run.bag),
        "complete": run.complete,
        "status": run.status,
        "reason": run.reason,
        **analysis.analyze(s, transient, epsilon),
    }
    return _finite(m)


def _finite(value):
    """NaN and inf become None, as ``--json`` prints them (null)."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def stability(scenario: str | Path | Mapping[str, Any] | Scenario, critical_delays: bool = False) -> dict:
    """The linear stability report of a scenario, what ``platoon stability --json`` prints.

    Arguments: ``scenario`` (as :func:`run`); ``critical_delays`` also computes tau* on the leader
    and predecessor links (paper laws only). The paper's laws (ovm, povm, tovm, fovm) get the
    analytic report (``continuous``, ``discrete``, ``criterion``, ...: docs/guide/stability-analysis.md);
    any other registered law the numerical linearisation of its controller.
    Raises ``InputError`` for a mixed platoon (``vehicles.overrides``), a law that cannot be
    linearised, or a scenario without an equilibrium.
    """
    from platoon_ros import stability_report

    s = load_scenario(scenario)
    try:
        return _finite(stability_report.report(s, critical_delays=critical_delays))
    except InputError:
        raise
    except PlatoonError as err:
        raise InputError(str(err)) from None


@dataclass(frozen=True)
class Sweep:
    """A finished sweep: ``table`` is ``out/results.parquet``; ``columns`` that table read back
    (column name -> list, a value per run in run order; the axes come right after ``run``)."""

    table: Path
    columns: dict[str, list]
    runs: int
    computed: int  # batches computed by this call (the rest were found stored: a resumed sweep)
    bags: list[Path]
    wall_time_s: float

    def rows(self) -> list[dict]:
        """The table as one dict per run, in run order."""
        names = list(self.columns)
        return [dict(zip(names, values)) for values in zip(*self.columns.values())]


def sweep(
    sweep_file: str | Path | Mapping[str, Any],
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    keep_bags: str | bool | None = None,
    force: bool = False,
) -> Sweep:
    """Run a parameter sweep or Monte Carlo study, what ``platoon sweep`` does (docs/guide/sweeps.md).

    Arguments: a sweep file, or its content as a mapping (``{"scenario": "config/ring_povm.yaml",
    "axes": {"model.a": [0.6, 1.4]}}``; a relative scenario path is taken from the working
    directory); ``out`` the output directory (as ``--out``: created, or a finished sweep resumed);
    ``workers`` the size of the local Dask cluster (default one worker per core) or ``scheduler`` an
    existing one's address (``tcp://HOST:PORT``), not both; ``keep_bags`` True or a predicate
    (``"collisions > 0"``) writes those runs' bags; ``force`` replaces what a sweep wrote in ``out``.
    Returns a :class:`Sweep`: the path of ``results.parquet`` and its rows (a row equals
    ``analyze(run(...))`` of that run's scenario, ``test/test_api.py``).
    Raises ``SweepError`` (an ``InputError``) for a bad sweep, option or ``out``.
    """
    from platoon_ros.sweep import driver, results, spec

    if isinstance(sweep_file, Mapping):
        what: str | Path | spec.SweepSpec = spec.parse(dict(sweep_file), Path.cwd())
    elif isinstance(sweep_file, (str, Path)):
        what = sweep_file
    else:
        raise InputError(f"sweep {show(sweep_file)}: give a sweep file path or a mapping of sweep keys")
    done = driver.sweep(what, out, workers=workers, scheduler=scheduler, keep_bags=keep_bags, force=force)
    columns, _meta = results.read(out)
    return Sweep(done.table, columns, done.runs, done.computed, [Path(b) for b in done.bags], done.wall_time_s)
