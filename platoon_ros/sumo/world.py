"""SUMO as the step kernel's world engine: SUMO advances the platoon's positions and velocities.

Each step j the kernel hands over the applied accelerations a_j; the platoon vehicles' speeds are
commanded to v_{j+1} = v_j + a_j dt (the open-road leader's: its prescribed v(j + 1)) with
``setSpeed`` under speed mode 0, SUMO makes one ballistic step of dt (x' = x + (v + v') dt / 2),
and the new positions (x_i(0) plus SUMO's odometer) and speeds are read back. Everything else on
the network (``world.traffic_flow``) is driven by SUMO's own car-following and lane-change models.
After each step the vehicle SUMO has ahead of every platoon vehicle is looked up: one that is not
its platoon predecessor is a cut-in (:attr:`SumoWorld.sensed`, :attr:`SumoWorld.events`).
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model import world as internal
from platoon_ros.model.platoon import Platoon, initial_state
from platoon_ros.model.spec import Scenario
from platoon_ros.sumo import binaries, net

LOOKAHEAD = 250.0  # m: how far a platoon vehicle's sensor sees the vehicle ahead
BIG = 1000.0  # m/s, m/s^2: limits SUMO must never apply to a platoon vehicle
CUT_IN, CUT_OUT = "cut_in", "cut_out"
TRAFFIC_TRUNCATED = "traffic_truncated"
MAX_HELD_TRAFFIC = 4_000_000  # background vehicle-steps held for the bag (about 0.5 GB)
INVALID = -1073741824.0  # libsumo/traci INVALID_DOUBLE_VALUE: no such value


class SumoFailed(PlatoonError):
    """SUMO stopped or lost a platoon vehicle during a run."""


@dataclass
class Sensed:
    """What vehicle i's own sensor sees ahead when that is not its platoon predecessor."""

    other: str  # the SUMO id of the vehicle ahead
    position: float  # its front, in the platoon's coordinate: x_i + head-to-head gap
    velocity: float
    acceleration: float


@dataclass
class Traffic:
    """The background vehicles at one step (``/world/traffic``)."""

    step: int
    ids: list[str] = field(default_factory=list)
    lanes: list[str] = field(default_factory=list)
    lane_position: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)


def platoon_id(i: int) -> str:
    return f"platoon_{i}"


class SumoWorld:
    """One SUMO simulation (libsumo in process; traci and sumo-gui with ``gui``) for one run."""

    def __init__(self, scenario: Scenario, gui: bool = False, record_traffic: bool = True, traci: bool = False):
        sc = scenario
        w = sc.world
        self.p = p = Platoon.from_scenario(scenario)
        if abs(p.dt * 1000 - round(p.dt * 1000)) > 1e-9:
            raise InputError(f"simulation.dt = {p.dt!r}: world.engine sumo needs a whole number of milliseconds")
        if gui:
            binaries.check_display()
        self.api = binaries.api(gui or traci)  # TraCI for the GUI (libsumo has none), or when asked
        self.gui = gui
        self.n = p.count
        self.ids = [platoon_id(i) for i in range(1, p.count + 1)]
        self.members = {vid: k for k, vid in enumerate(self.ids)}
        self.flow = float(w.traffic_flow)
        self.policy = w.cut_in_policy
        self.record_traffic = record_traffic
        self.x0, self.v0 = initial_state(scenario)
        self.tmp = Path(tempfile.mkdtemp(prefix="platoon_sumo-"))
        self.started = False
        self.sensed: dict[int, Sensed] = {}  # 0-based vehicle index -> the other vehicle it senses
        self.closest: dict[int, float] = {}  # 0-based vehicle index -> the closest gap of its episode so far
        self.events: list[tuple[int, str, int, float, str]] = []  # (step, kind, vehicle id, gap, detail)
        self.traffic: list[Traffic] = []
        self.held = 0  # vehicle-steps in self.traffic (a consumer that sends them on may take them out)
        try:
            road = sc.road
            lane = (road.lanes or (0,))[0]  # the platoon drives in the first of its lanes
            if road.ring:
                assert p.ring_length is not None  # a ring has its length once resolved
                self.road = net.build_ring(self.tmp, p.ring_length)
            else:
                assert road.net is not None  # road.type sumo: world_keys requires road.net
                self.road = net.load_road(road.net, list(road.route or ()), list(road.lanes or (lane,)))
            self.lane = lane
            # who has a sensor ahead: every follower (the open-road leader is prescribed)
            self.sensing = list(range(self.n - (0 if self.road.loop else 1)))
            routes = self._write_routes(sc, lane)
            self._start(routes, int(w.seed or 0))
        except BaseException:
            self.close()
            raise

    # --- set-up ------------------------------------------------------------------------------
    def _write_routes(self, sc: Scenario, lane: int) -> Path:
        road = self.road
        length = sc.vehicles.length
        lines = [
            "<routes>",
            f'  <vType id="platoon" length="{length!r}" minGap="0" maxSpeed="{BIG}" accel="{BIG}" decel="4.5" '
            f'emergencyDecel="9" sigma="0" speedFactor="1" speedDev="0" color="0,0.6,1"/>',
            '  <vType id="human" length="5" minGap="2.5" maxSpeed="12" accel="2.6" decel="4.5" sigma="0.5" '
            'speedFactor="1.0" speedDev="0.1" lcKeepRight="10" lcAssertive="3" lcSpeedGain="1" color="1,0.6,0"/>',
        ]
        for i, (x, v) in enumerate(zip(self.x0, self.v0), start=1):
            edges, pos = self._route_from(float(x))
            lines.append(f'  <route id="r{i}" edges="{" ".join(edges)}"/>')
            lines.append(
                f'  <vehicle id="{platoon_id(i)}" type="platoon" route="r{i}" depart="0" departLane="{lane}" '
                f'departPos="{pos!r}" departSpeed="{max(float(v), 0.0)!r}" insertionChecks="none"/>'
            )
        if self.flow > 0:
            if road.loop:
                raise InputError("world.traffic_flow > 0: background traffic needs road.type sumo (not the ring)")
            lines.append(f'  <route id="traffic" edges="{" ".join(road.route)}"/>')
            reserved = set(sc.road.lanes or (lane,))
            others = [k for k in range(road.lanes[0]) if k not in reserved] or [lane]
            end = sc.simulation.duration
            for k in others:
                lines.append(
                    f'  <flow id="traffic_lane{k}" type="human" route="traffic" begin="0" end="{end!r}" '
                    f'vehsPerHour="{self.flow / len(others)!r}" departLane="{k}" departSpeed="max" '
                    'departPos="random_free"/>'
                )
        lines.append("</routes>")
        out = self.tmp / "platoon.rou.xml"
        out.write_text("\n".join(lines) + "\n")
        return out

    def _route_from(self, x: float) -> tuple[list[str], float]:
        """The edges vehicle at route distance x drives (the ring: enough laps) and its position on the first."""
        road = self.road
        if road.loop:
            x %= road.length
            top = self.p.steps * self.p.dt * BIG  # never reached: the run ends first
            laps = min(math.ceil(top / road.length) + 2, 10_000)
        else:
            laps = 1
        offset = 0.0
        for k, length in enumerate(road.lengths):
            if x < offset + length or k == len(road.lengths) - 1:
                edges = [
                    road.route[(k + m) % len(road.route)]
                    for m in range(len(road.route) * laps - (0 if road.loop else k))
                ]
                if x > offset + length:
                    raise InputError(f"road.route: {road.length:g} m long, the platoon starts at up to {x:g} m")
                return edges, x - offset
            offset += length
        return [], 0.0  # (an empty route: refused at load)

    def _start(self, routes: Path, seed: int) -> None:
        args = [
            binaries.binary("sumo-gui" if self.gui else "sumo"),
            "-n", str(self.road.net), "-r", str(routes),
            "--step-length", repr(self.p.dt), "--step-method.ballistic", "true",
            "--seed", str(seed), "--begin", "0",
            "--time-to-teleport", "-1", "--collision.action", "none", "--collision.check-junctions", "false",
            "--no-step-log", "true", "--no-warnings", "true",
        ]  # fmt: skip
        if self.gui:
            args += ["--start", "true", "--quit-on-end", "true"]
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # traci's "Retrying in 1 seconds"
                self.api.start(args)
        except Exception as err:  # noqa: BLE001 - libsumo raises its own TraCIException or a FatalTraCIError
            raise SumoFailed(f"SUMO did not start: {binaries.one_line(err)}") from None
        self.started = True
        self.api.simulationStep()  # the platoon departs at t = 0
        present = set(self.api.vehicle.getIDList())
        missing = [vid for vid in self.ids if vid not in present]
        if missing:
            raise SumoFailed(f"SUMO did not insert {', '.join(missing[:5])}")
        for vid in self.ids:
            self.api.vehicle.setSpeedMode(vid, 0)  # the commanded speed, as it is
            self.api.vehicle.setLaneChangeMode(vid, 0)  # platoon vehicles keep their lane
        self._speed = self.v0.copy()
        self._detect(0, self.x0)

    # --- the kernel's world engine --------------------------------------------------------------
    def advance(self, kernel: Any, j: int, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_{j+1}, v_{j+1}) of shape (1, N): SUMO's step from the applied accelerations ``acc``."""
        if kernel.runs != 1:
            raise InputError("world.engine sumo: one run at a time (no sweeps of a, b)")
        x, v = kernel.position[j], kernel.velocity[j]
        _, target = internal.advance(kernel.p, kernel.disturbances, j, x, v, acc.copy(), kernel.leader_profile)
        veh = self.api.vehicle
        for k, vid in enumerate(self.ids):
            if v[0, k] != self._speed[k]:  # a set_velocity disturbance changed v_j
                veh.setPreviousSpeed(vid, float(v[0, k]))
            veh.setSpeed(vid, max(float(target[0, k]), 0.0))
        self.api.simulationStep()
        x_next, v_next = np.empty_like(x), np.empty_like(v)
        for k, vid in enumerate(self.ids):
            try:
                d, speed = veh.getDistance(vid), veh.getSpeed(vid)
            except Exception:  # noqa: BLE001 - SUMO no longer knows the vehicle: it reached its route's end
                d = INVALID
            if d <= INVALID:
                raise InputError(
                    f"road.route: vehicle {k + 1} reached the end of the route at t = {(j + 1) * self.p.dt:g} s "
                    "(a longer route, or a shorter simulation.duration)"
                ) from None
            x_next[0, k] = self.x0[k] + d
            v_next[0, k] = speed
        self._speed = v_next[0].copy()
        self._detect(j + 1, x_next[0])
        return x_next, v_next

    def _detect(self, step: int, x: np.ndarray) -> None:
        """The vehicle ahead of every platoon vehicle; cut-in and cut-out events; the traffic."""
        if self.flow <= 0:
            return  # nobody but the platoon on the road
        veh = self.api.vehicle
        for k in self.sensing:
            ahead = veh.getLeader(self.ids[k], LOOKAHEAD)
            other = ahead[0] if ahead and ahead[0] and ahead[0] not in self.members else None
            before = self.sensed.get(k)
            if before is not None and before.other != other:  # the episode ends: its closest gap
                del self.sensed[k]
                closest = self.closest.pop(k)
                self.events.append(
                    (step, CUT_OUT, k + 1, closest, f"{before.other} no longer ahead of vehicle {k + 1} "
                     f"(closest {closest:.1f} m)")
                )  # fmt: skip
            if other is None:
                continue
            gap = float(ahead[1] + veh.getMinGap(self.ids[k]) + veh.getLength(other))  # head to head
            self.sensed[k] = Sensed(other, float(x[k] + gap), veh.getSpeed(other), veh.getAcceleration(other))
            if k not in self.closest:
                self.closest[k] = gap
                self.events.append((step, CUT_IN, k + 1, gap, f"{other} cut in ahead of vehicle {k + 1} ({gap:.1f} m)"))
            self.closest[k] = min(self.closest[k], gap)
        if self.record_traffic:
            t = Traffic(step)
            for vid in veh.getIDList():
                if vid in self.members:
                    continue
                px, py = veh.getPosition(vid)
                t.ids.append(vid)
                t.lanes.append(veh.getLaneID(vid))
                t.lane_position.append(veh.getLanePosition(vid))
                t.x.append(px)
                t.y.append(py)
                t.speed.append(veh.getSpeed(vid))
            self.traffic.append(t)
            self.held += len(t.ids)
            if self.held > MAX_HELD_TRAFFIC:  # memory stays bounded: the bag says where it stopped
                self.record_traffic = False
                self.events.append(
                    (step, TRAFFIC_TRUNCATED, 0, float(step), f"traffic recorded up to step {step} only "
                     f"(over {MAX_HELD_TRAFFIC} vehicle-steps held)")
                )  # fmt: skip

    def close(self) -> None:
        """Stop SUMO and remove the files this world wrote (its own temporary directory)."""
        if self.started:
            self.started = False
            try:
                self.api.close()
            except Exception:  # noqa: BLE001,S110 - SUMO already gone: nothing left to stop
                pass
        shutil.rmtree(self.tmp, ignore_errors=True)
