""":func:`read_run` reads a run's ``world/states``, ``world/scenario`` and ``world/events`` back
into arrays; :func:`read_topic` and :func:`read_broadcasts` read one topic."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros.bag.errors import BagError
from platoon_ros.bag.scan import _Scan, iter_raw
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import interface
from platoon_ros.ros.interface import PLATOON_STATE, STRING, WORLD_EVENT, namespace_of, resolve
from platoon_ros.scenario import ScenarioError, recorded


@dataclass
class RecordedRun:
    """A run read back from a bag. Arrays have shape (states, count)."""

    path: Path
    scenario: Scenario
    step: np.ndarray
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    events: list[dict] = field(default_factory=list)
    complete: bool = True
    namespace: str = "/"  # the platoon's namespace: its topics are under it


class _RunTopics:
    """The topics :func:`read_run` reads, as a set ``_Scan.messages`` tests each topic against:
    ``world/scenario``, ``world/states``, ``world/events`` under ``namespace``, or under any
    namespace (None); ``seen`` collects the namespaces whose states it met."""

    RELATIVE = {
        interface.STATES_TOPIC: PLATOON_STATE,
        interface.SCENARIO_TOPIC: STRING,
        interface.EVENTS_TOPIC: WORLD_EVENT,
    }

    def __init__(self, namespace: str | None):
        self.namespace = namespace
        self.seen: list[str] = []

    def split(self, topic: str) -> tuple[str, str] | None:
        """(namespace, relative name) of a run topic, or None."""
        for rel in self.RELATIVE:
            if topic.endswith("/" + rel):
                ns = topic[: -len(rel) - 1] or "/"
                if self.namespace is None or ns == self.namespace:
                    return ns, rel
        return None

    def __contains__(self, topic: object) -> bool:
        got = self.split(topic) if isinstance(topic, str) else None
        if got is not None and got[1] == interface.STATES_TOPIC and got[0] not in self.seen:
            self.seen.append(got[0])
        return got is not None


def read_run(path: str | Path, namespace: str | None = None) -> RecordedRun:
    """A run's scenario and ``world/states`` as arrays.

    ``namespace``: the platoon's (a run with ``--namespace NS`` records ``/NS/world/states``);
    None finds it, and refuses a bag that holds more than one platoon (a recording of a domain
    with several namespaced runs) without it. Partial (``complete`` False) if the bag was cut
    short or damaged: then the arrays hold the consecutive steps read before the first missing
    one, never a run with a hole in it.
    """
    from platoon_ros import codec

    if namespace is not None:
        if problem := interface.namespace_problem(namespace):
            raise BagError(f"--namespace: {problem}")
        namespace = namespace_of(namespace)
    scenario_text: dict[str, str] = {}
    steps: dict[str, list[int]] = {}
    stamps: dict[str, list[int]] = {}
    xs: dict[str, list[Any]] = {}
    vs: dict[str, list[Any]] = {}
    accs: dict[str, list[Any]] = {}
    events: dict[str, list[dict]] = {}
    wanted = _RunTopics(namespace)
    scan = _Scan(path)
    for n, (topic, msgtype, _t, data) in enumerate(scan.messages(wanted)):
        where = wanted.split(topic)
        assert where is not None  # messages() yields only the topics ``wanted`` contains
        ns, rel = where
        if msgtype != wanted.RELATIVE[rel]:
            raise BagError(f"bag {str(path)!r}: {topic} has type {msgtype!r}, not {wanted.RELATIVE[rel]}")
        try:
            if rel == interface.STATES_TOPIC:
                stamp, step, x, v, a = codec.decode_platoon_state(data)
                steps.setdefault(ns, []).append(step)
                stamps.setdefault(ns, []).append(stamp)
                xs.setdefault(ns, []).append(x)
                vs.setdefault(ns, []).append(v)
                accs.setdefault(ns, []).append(a)
            elif rel == interface.SCENARIO_TOPIC and ns not in scenario_text:
                scenario_text[ns] = _decode_string(data)
            elif rel == interface.EVENTS_TOPIC:
                events.setdefault(ns, []).append(_decode_event(data))
        except codec.Malformed as err:  # bytes that are not what the schema says
            raise BagError(f"bag {str(path)!r}: message {n} on {topic} is not valid CDR ({err})") from None
    platoons = sorted(set(wanted.seen) | set(scenario_text))
    if len(platoons) > 1:
        raise BagError(
            f"bag {str(path)!r} holds the runs of namespaces {', '.join(platoons)}: choose one with --namespace"
        )
    ns = platoons[0] if platoons else (namespace or "/")
    return _run_arrays(
        path,
        ns,
        scan.complete,
        scenario_text.get(ns),
        steps.get(ns, []),
        stamps.get(ns, []),
        xs.get(ns, []),
        vs.get(ns, []),
        accs.get(ns, []),
        events.get(ns, []),
    )


def _run_arrays(path, ns, complete, scenario_text, steps, stamps, xs, vs, accs, events) -> RecordedRun:
    """One platoon's messages checked and stacked (:func:`read_run`)."""
    scenario_topic, states_topic = resolve(interface.SCENARIO_TOPIC, ns), resolve(interface.STATES_TOPIC, ns)
    if scenario_text is None:
        raise BagError(f"bag {str(path)!r}: no {scenario_topic} message (not a platoon_ros run?)")
    if not xs:
        raise BagError(f"bag {str(path)!r}: no {states_topic} messages")
    from platoon_ros.errors import InputError
    from platoon_ros.untrusted import load_yaml

    try:  # a bag's contents are input too: bounded parsing
        scenario = load_yaml(scenario_text, f"bag {str(path)!r}: {scenario_topic}")
    except InputError as err:
        raise BagError(str(err)) from None
    if not isinstance(scenario, dict):
        raise BagError(f"bag {str(path)!r}: {scenario_topic} does not hold a scenario mapping")
    try:  # validated again: the typed scenario of a bag is as trustworthy as a file's
        typed = recorded(scenario)
    except ScenarioError as err:
        raise BagError(f"bag {str(path)!r}: {scenario_topic}: {err}") from None
    if len({len(x) for x in xs}) != 1:
        raise BagError(f"bag {str(path)!r}: {states_topic} messages disagree on the number of vehicles")
    order = np.argsort(np.asarray(steps), kind="stable")
    gaps = np.flatnonzero(np.diff(np.asarray(steps)[order]) != 1)
    if gaps.size:
        if complete:  # a whole, undamaged file with a hole: not a run this tool can analyse
            at = np.asarray(steps)[order]
            raise BagError(
                f"bag {str(path)!r}: {states_topic} goes from step {at[gaps[0]]} to step "
                f"{at[gaps[0] + 1]} (states missing, though the file is complete)"
            )
        order = order[: gaps[0] + 1]  # a damaged file: the consecutive prefix (it is partial anyway)
    return RecordedRun(
        path=Path(path),
        scenario=typed,
        step=np.asarray(steps)[order],
        time=np.asarray(stamps, dtype=np.int64)[order] / 1e9,
        position=np.vstack(xs)[order],
        velocity=np.vstack(vs)[order],
        acceleration=np.vstack(accs)[order],
        events=events,
        complete=complete,
        namespace=ns,
    )


def _decode_string(data: bytes) -> str:
    """Old name: ``codec.decode_string`` (raises ``codec.Malformed``)."""
    from platoon_ros import codec

    return codec.decode_string(data)


def _decode_event(data: bytes) -> dict:
    """A WorldEvent's fields as a dict (``codec.decode_event``; raises ``codec.Malformed``)."""
    from platoon_ros import codec

    _stamp, step, category, kind, vid, value, detail = codec.decode_event(data)
    return {"step": step, "category": category, "kind": kind, "vehicle_id": vid, "value": value, "detail": detail}


def read_topic(path: str | Path, topic: str) -> list[tuple[int, bytes]]:
    """Every (log_time_ns, data) of one topic, in file order (partial if the file was cut short)."""
    return [(t, data) for _topic, _type, t, data in iter_raw(path, {topic})]


BROADCAST_FIELDS = ("slot", "stamp_ns", "position", "velocity", "acceleration", "command")


def read_broadcasts(path: str | Path, topic: str) -> dict[str, np.ndarray]:
    """The last copy of each slot of one VehicleState topic (a ``/vehicle_<k>/position`` broadcast
    as the channel delivered it): field of ``BROADCAST_FIELDS`` -> array over slots, in slot order."""
    from platoon_ros import codec

    last: dict[int, tuple] = {}
    for _t, data in read_topic(path, topic):
        stamp, _vid, x, v, a, u, slot, frame_id = codec.decode_vehicle_state(data)
        if not frame_id:  # the slot's last copy (the others carry frame_id "more")
            last[slot] = (slot, stamp, x, v, a, u)
    rows = [last[s] for s in sorted(last)]
    cols = list(zip(*rows)) if rows else [()] * len(BROADCAST_FIELDS)
    return {
        name: np.array(col, dtype=np.int64 if i < 2 else float)
        for i, (name, col) in enumerate(zip(BROADCAST_FIELDS, cols))
    }
