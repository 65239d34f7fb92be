"""The peer: a SUMO 1.28 ring driven by a Python OVM controller over TraCI (and libsumo).

The ring is built at run time in a temporary directory (``netconvert`` from the eclipse-sumo
package, four edges whose lengths sum to L, no internal links, so the ring is exactly L long).
Vehicles start where ours do (``model.platoon.initial_state``: x_i = h i + r_i, v_i = V(h) + r'_i),
length 5 m, ``insertionChecks="none"``, ``--time-to-teleport -1``, collisions ignored, speed mode 32
and the ballistic update (x' = x + (v + v') dt / 2, the paper's Heun rule). Each step the
controller reads every vehicle's speed and leader, takes the head-to-head headway as
``getLeader`` gap + minGap + leader length, computes OVM's a [V(h) - v]
and the scenario's V, and sets v + a dt with ``setSpeed``.

Styles: ``traci`` (plain per-vehicle calls: getSpeed, getLeader, setSpeed), ``traci_subscriptions``
(speed and leader subscribed, one getAllSubscriptionResults per step), ``libsumo`` (the plain
calls, in process) and ``libsumo_no_control`` (SUMO's own car-following, nobody calling it).
"""

from __future__ import annotations

import math
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

STYLES = ("traci", "traci_subscriptions", "libsumo", "libsumo_no_control")
MIN_GAP = 2.5
VEHICLE_LENGTH = 5.0
MAX_SPEED = 60.0  # m/s: the lane limit and vType maxSpeed, far above anything OVM commands here


def sumo_home() -> Path:
    import sumo

    return Path(sumo.SUMO_HOME)


def binary(name: str) -> str:
    return str(sumo_home() / "bin" / name)


def build_ring(directory: Path, length: float, scenario: dict, laps: int) -> dict[str, Path]:
    """A ring of ``length`` m (four straight edges with explicit lengths) plus the vehicles' routes,
    each ``laps`` times round the ring (long enough for the run: no re-routing in the loop)."""
    from platoon_ros.model.platoon import initial_state

    r = length / (2 * math.pi)
    nodes = [(r * math.cos(k * math.pi / 2), r * math.sin(k * math.pi / 2)) for k in range(4)]
    (directory / "ring.nod.xml").write_text(
        "<nodes>\n"
        + "".join(f'  <node id="n{k}" x="{x:.3f}" y="{y:.3f}" type="priority"/>\n' for k, (x, y) in enumerate(nodes))
        + "</nodes>\n"
    )
    quarter = length / 4
    (directory / "ring.edg.xml").write_text(
        "<edges>\n"
        + "".join(
            f'  <edge id="e{k}" from="n{k}" to="n{(k + 1) % 4}" numLanes="1" speed="{MAX_SPEED}" '
            f'length="{quarter:.6f}"/>\n'
            for k in range(4)
        )
        + "</edges>\n"
    )
    net = directory / "ring.net.xml"
    done = subprocess.run(
        [
            binary("netconvert"),
            "-n",
            str(directory / "ring.nod.xml"),
            "-e",
            str(directory / "ring.edg.xml"),
            "-o",
            str(net),
            "--no-internal-links",
            "true",
            "--no-turnarounds",
            "true",
            "--offset.disable-normalization",
            "true",
            "--no-warnings",
            "true",
        ],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise RuntimeError(f"netconvert failed: {done.stderr.strip().splitlines()[-1:]}")
    x0, v0 = initial_state(scenario)
    lines = [
        "<routes>",
        f'  <vType id="car" length="{VEHICLE_LENGTH}" minGap="{MIN_GAP}" maxSpeed="{MAX_SPEED}" accel="50" decel="50" '
        'emergencyDecel="50" sigma="0" speedFactor="1" speedDev="0"/>',
    ]
    for k in range(4):
        loop = " ".join(f"e{(k + e) % 4}" for e in range(4 * laps))
        lines.append(f'  <route id="r{k}" edges="{loop}"/>')
    for i, (x, v) in enumerate(zip(x0, v0), start=1):
        x = float(x) % length
        edge = min(int(x // quarter), 3)
        lines.append(
            f'  <vehicle id="v{i}" type="car" route="r{edge}" depart="0" departLane="0" '
            f'departPos="{x - edge * quarter:.6f}" departSpeed="{float(v):.6f}" insertionChecks="none"/>'
        )
    lines.append("</routes>")
    routes = directory / "ring.rou.xml"
    routes.write_text("\n".join(lines) + "\n")
    return {"net": net, "routes": routes}


def ring_scenario(count: int, steps: int, a: float = 2.4) -> dict:
    """The paper's ring (cosine V, h = 22 m, L = 22 N) under OVM, as ours runs it."""
    from platoon_ros.scenario import load_scenario

    return load_scenario(
        Path(__file__).resolve().parent.parent / "config" / "paper" / "sim1_1_ovm_a2p4.yaml",
        [
            f"vehicles.count={count}",
            f"road.length={22.0 * count}",
            f"model.a={a}",
            f"simulation.duration={steps * 0.1:.1f}",
        ],
    )


def run(style: str, scenario: dict, steps: int) -> dict:
    """Drive ``steps`` steps; returns the seconds of the stepping loop alone and a sanity check."""
    from platoon_ros.model.platoon import Platoon

    p = Platoon.from_scenario(scenario)
    n, dt, L = p.count, p.dt, p.ring_length
    with tempfile.TemporaryDirectory(prefix="platoon_bench_sumo-") as tmp:
        laps = math.ceil(steps * dt * MAX_SPEED / L) + 2
        files = build_ring(Path(tmp), L, scenario, laps)
        args = [
            "-n",
            str(files["net"]),
            "-r",
            str(files["routes"]),
            "--step-length",
            f"{dt}",
            "--step-method.ballistic",
            "true",
            "--time-to-teleport",
            "-1",
            "--collision.action",
            "none",
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--begin",
            "0",
            "--seed",
            "1",
        ]
        if style.startswith("libsumo"):
            import libsumo as api

            api.start([binary("sumo"), *args])
        else:
            import traci as api

            api.start([binary("sumo"), *args])
        try:
            api.simulationStep()  # departures at t = 0
            ids = [f"v{i}" for i in range(1, n + 1)]
            if len(api.vehicle.getIDList()) != n:
                raise RuntimeError(f"SUMO inserted {len(api.vehicle.getIDList())} of {n} vehicles")
            if style != "libsumo_no_control":
                for vid in ids:
                    api.vehicle.setSpeedMode(vid, 32)  # SUMO applies the commanded speed as it is
            length_of = {vid: VEHICLE_LENGTH for vid in ids}
            if style == "traci_subscriptions":
                from traci import constants as tc

                for vid in ids:
                    api.vehicle.subscribe(vid, [tc.VAR_SPEED, tc.VAR_LANEPOSITION])
                    api.vehicle.subscribeLeader(vid, L)
            V, a = p.V, p.a
            h = np.empty(n)
            v = np.empty(n)
            t0 = time.perf_counter()
            for _ in range(steps):
                if style == "libsumo_no_control":
                    api.simulationStep()
                    continue
                if style == "traci_subscriptions":
                    res = api.vehicle.getAllSubscriptionResults()
                    for k, vid in enumerate(ids):
                        r = res[vid]
                        leader = r[tc.VAR_LEADER]
                        v[k] = r[tc.VAR_SPEED]
                        h[k] = leader[1] + MIN_GAP + length_of[leader[0]] if leader and leader[0] else math.nan
                else:
                    for k, vid in enumerate(ids):
                        v[k] = api.vehicle.getSpeed(vid)
                        leader = api.vehicle.getLeader(vid, L)
                        h[k] = leader[1] + MIN_GAP + length_of[leader[0]] if leader and leader[0] else math.nan
                acc = a * (V(h) - v)  # OVM
                target = v + acc * dt
                for k, vid in enumerate(ids):
                    api.vehicle.setSpeed(vid, float(target[k]))
                api.simulationStep()
            loop_s = time.perf_counter() - t0
            check = _headway_check(api, ids, L)
        finally:
            api.close()
    return {"style": style, "count": n, "steps": steps, "loop_s": loop_s, "step_s": loop_s / steps, **check}


def _headway_check(api, ids, L) -> dict:
    """Headways at the end: every vehicle still has a leader, and they sum to the ring length."""
    hs = []
    for vid in ids:
        leader = api.vehicle.getLeader(vid, L)
        if not leader or not leader[0]:
            return {"headways_ok": False}
        hs.append(leader[1] + MIN_GAP + VEHICLE_LENGTH)
    return {
        "headways_ok": bool(abs(sum(hs) - L) < 1e-3 * L),
        "headway_min": min(hs),
        "headway_max": max(hs),
        "speed_mean": float(np.mean([api.vehicle.getSpeed(v) for v in ids])),
    }


if __name__ == "__main__":
    import sys

    n, steps = int(sys.argv[1]), int(sys.argv[2])
    for style in sys.argv[3:] or STYLES:
        print(run(style, ring_scenario(n, steps), steps))
