"""The ``world`` section and the ``road.type: sumo`` keys of a scenario, checked (one line each).

``world.engine`` says what advances the state: ``internal`` (the integrator, ``model.kernel``) or
``sumo`` (``platoon_ros.sumo``). Checking needs no SUMO installed: only running does.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from platoon_ros.model import controllers
from platoon_ros.model.errors import ScenarioError
from platoon_ros.untrusted import show, show_path

ENGINES = ("internal", "sumo")
CUT_IN_POLICIES = ("fallback", "keep")
MAX_FLOW = 20_000.0  # veh/h over all lanes
MAX_LANE = 100  # lane indices below this (SUMO edges have far fewer)
MAX_ROUTE_EDGES = 10_000


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate(s: dict, base: Path | None) -> None:
    """In place: ``world`` and ``road``'s SUMO keys checked, defaults derived, ``road.net`` absolute."""
    w, road = s["world"], s["road"]
    if w["engine"] not in ENGINES:
        raise ScenarioError(f"world.engine = {show(w['engine'])}: must be one of {', '.join(ENGINES)}")
    sumo = w["engine"] == "sumo"
    if w["seed"] is None:
        w["seed"] = s["initial"]["perturbation"]["seed"]
    if not _is_int(w["seed"]) or not 0 <= w["seed"] < 2**31:
        raise ScenarioError(f"world.seed = {show(w['seed'])}: must be a whole number in [0, 2^31)")
    flow = w["traffic_flow"]
    if isinstance(flow, bool) or not isinstance(flow, (int, float)) or not 0 <= flow <= MAX_FLOW:
        raise ScenarioError(
            f"world.traffic_flow = {show(flow)}: must be a number of vehicles per hour in [0, {MAX_FLOW:g}]"
        )
    w["traffic_flow"] = float(flow)
    if w["cut_in_policy"] not in CUT_IN_POLICIES:
        raise ScenarioError(
            f"world.cut_in_policy = {show(w['cut_in_policy'])}: must be one of {', '.join(CUT_IN_POLICIES)}"
        )
    if not isinstance(w["gui"], bool):
        raise ScenarioError(f"world.gui = {show(w['gui'])}: must be true or false")
    if not sumo:
        for key in ("traffic_flow", "gui"):
            if w[key]:
                raise ScenarioError(f"world.{key} = {show(w[key])}: only with world.engine sumo")
    if sumo:
        ms = s["simulation"]["dt"] * 1000
        if abs(ms - round(ms)) > 1e-9 * max(1.0, ms):
            raise ScenarioError(
                f"simulation.dt = {show(s['simulation']['dt'])}: world.engine sumo steps whole milliseconds"
            )
        if w["traffic_flow"] > 0:
            if road["type"] != "sumo":
                raise ScenarioError("world.traffic_flow > 0: background traffic needs road.type sumo (a network)")
            laws = {s["model"]["type"], *(o["model"]["type"] for o in s["vehicles"].get("overrides", ()))}
            for name in sorted(laws):
                if controllers.law_class(name).memory:
                    raise ScenarioError(
                        f"model.type = {name}: a law with memory cannot take a cut-in's sensed predecessor yet "
                        "(world.traffic_flow must be 0)"
                    )
    _validate_road(road, sumo, base)


def _validate_road(road: dict, sumo: bool, base: Path | None) -> None:
    if road["type"] != "sumo":
        for key in ("net", "route", "lane", "lanes"):
            if road[key] is not None:
                raise ScenarioError(f"road.{key}: only for road.type sumo")
        if road["type"] == "open" and sumo:
            raise ScenarioError("road.type = 'open' with world.engine sumo: use road.type sumo (a network) or ring")
        return
    if not sumo:
        raise ScenarioError("road.type = 'sumo': needs world.engine sumo")
    net = road["net"]
    if not isinstance(net, str) or not net:
        raise ScenarioError(f"road.net = {show(net)}: must be the path of a SUMO .net.xml file")
    path = Path(net)
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.is_file():
        raise ScenarioError(f"road.net = {show_path(path)}: no such file")
    road["net"] = str(path.resolve())
    route = road["route"]
    if (
        not isinstance(route, list)
        or not route
        or len(route) > MAX_ROUTE_EDGES
        or not all(isinstance(e, str) and e and len(e) <= 200 for e in route)
    ):
        raise ScenarioError(
            f"road.route = {show(route)}: must be a list of 1..{MAX_ROUTE_EDGES} edge ids (non-empty strings)"
        )
    road["lanes"], road["lane"] = _lanes(road["lanes"], road["lane"]), None  # lane: an alias, gone once resolved
    from platoon_ros.sumo.net import load_road

    load_road(road["net"], route, road["lanes"])  # the file read safely, the route checked on the network


def _lanes(lanes: Any, lane: Any) -> list[int]:
    """road.lanes (the lanes reserved for the platoon: it drives in the first, background traffic
    enters on the others) from road.lanes or its alias road.lane (one index), checked."""
    if lane is not None:
        if lanes is not None:
            raise ScenarioError("road.lane and road.lanes: give one (road.lane: k is road.lanes: [k])")
        if not _is_int(lane) or not 0 <= lane < MAX_LANE:
            raise ScenarioError(f"road.lane = {show(lane)}: must be a lane index >= 0 (0: the rightmost)")
        return [lane]
    if lanes is None:
        return [0]
    if _is_int(lanes):
        lanes = [lanes]
    if (
        not isinstance(lanes, list)
        or not 1 <= len(lanes) <= MAX_LANE
        or not all(_is_int(k) and 0 <= k < MAX_LANE for k in lanes)
        or len(set(lanes)) != len(lanes)
    ):
        raise ScenarioError(
            f"road.lanes = {show(lanes)}: must be a list of distinct lane indices >= 0 (0: the rightmost), "
            "the platoon's lane first"
        )
    return list(lanes)
