"""SUMO networks and route files for a run: the paper's ring, a straight highway, a given net.

A :class:`Road` is what the world engine needs of a network: the edges of the platoon's route
with their lengths and lane counts, and the net file SUMO loads.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from platoon_ros.errors import InputError
from platoon_ros.sumo.binaries import binary
from platoon_ros.untrusted import show, show_path

MAX_NET_BYTES = 64 << 20  # a .net.xml SUMO reads
RING_EDGES = 4
LANE_SPEED = 1000.0  # m/s on the generated ring: no speed limit the paper's ring does not have


class NetError(InputError):
    """A network file or a route that SUMO cannot drive the platoon along."""


@dataclass(frozen=True)
class Road:
    net: Path
    route: tuple[str, ...]  # the platoon's edges, in order (the ring: one lap)
    lengths: tuple[float, ...]  # each route edge's length (m)
    lanes: tuple[int, ...]  # each route edge's lane count
    loop: bool  # the ring: the route repeats

    @property
    def length(self) -> float:
        return math.fsum(self.lengths)


def _netconvert(args: list[str], what: str) -> None:
    done = subprocess.run([binary("netconvert"), *args], capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise NetError(f"{what}: netconvert failed: {show(last)}")


def build_ring(directory: Path, length: float) -> Road:
    """A one-lane ring of exactly ``length`` m: four edges with explicit lengths on a circle's
    quarter points, no internal links (a vehicle passes from one lane's end to the next's start)."""
    r = length / (2 * math.pi)
    points = [
        (r * math.cos(k * 2 * math.pi / RING_EDGES), r * math.sin(k * 2 * math.pi / RING_EDGES))
        for k in range(RING_EDGES)
    ]
    nodes = "".join(f'  <node id="n{k}" x="{x:.3f}" y="{y:.3f}" type="priority"/>\n' for k, (x, y) in enumerate(points))
    quarter = length / RING_EDGES
    edges = ""
    for k in range(RING_EDGES):
        # the shape follows the arc, so the GUI shows a circle; the length attribute is what counts
        arc = [(r * math.cos(a), r * math.sin(a)) for a in _arc(k)]
        shape = " ".join(f"{x:.3f},{y:.3f}" for x, y in arc)
        edges += (
            f'  <edge id="ring{k}" from="n{k}" to="n{(k + 1) % RING_EDGES}" numLanes="1" speed="{LANE_SPEED}" '
            f'length="{quarter!r}" shape="{shape}"/>\n'
        )
    (directory / "ring.nod.xml").write_text(f"<nodes>\n{nodes}</nodes>\n")
    (directory / "ring.edg.xml").write_text(f"<edges>\n{edges}</edges>\n")
    net = directory / "ring.net.xml"
    _netconvert(
        [
            "-n", str(directory / "ring.nod.xml"), "-e", str(directory / "ring.edg.xml"), "-o", str(net),
            "--no-internal-links", "true", "--no-turnarounds", "true",
            "--offset.disable-normalization", "true", "--no-warnings", "true",
        ],
        "road.type ring",
    )  # fmt: skip
    ids = tuple(f"ring{k}" for k in range(RING_EDGES))
    return Road(net, ids, (quarter,) * RING_EDGES, (1,) * RING_EDGES, loop=True)


def _arc(k: int, points: int = 8) -> list[float]:
    start = k * 2 * math.pi / RING_EDGES
    return [start + (2 * math.pi / RING_EDGES) * m / points for m in range(points + 1)]


def build_highway(
    path: Path, length: float = 6000.0, lanes: int = 3, speed: float = 33.33, entry: float = 400.0
) -> None:
    """A straight road of ``lanes`` lanes: edge ``entry`` (``entry`` m, where the platoon starts and
    background traffic enters at random free places) then edge ``hw`` (config/sumo_highway.net.xml)."""
    path = Path(path)
    d = path.parent
    (d / "highway.nod.xml").write_text(
        '<nodes>\n  <node id="a" x="0" y="0" type="priority"/>\n'
        f'  <node id="b" x="{entry:g}" y="0" type="priority"/>\n'
        f'  <node id="c" x="{length:g}" y="0" type="priority"/>\n</nodes>\n'
    )
    (d / "highway.edg.xml").write_text(
        f'<edges>\n  <edge id="entry" from="a" to="b" numLanes="{lanes}" speed="{speed:g}"/>\n'
        f'  <edge id="hw" from="b" to="c" numLanes="{lanes}" speed="{speed:g}"/>\n</edges>\n'
    )
    _netconvert(
        ["-n", str(d / "highway.nod.xml"), "-e", str(d / "highway.edg.xml"), "-o", str(path), "--no-warnings", "true"],
        "highway",
    )
    for name in ("highway.nod.xml", "highway.edg.xml"):
        (d / name).unlink()


def load_road(net: str | Path, route: list[str], lanes: list[int]) -> Road:
    """A given network and the platoon's route along it, checked: the file is a bounded regular
    file, every edge exists, each leads to the next, and every edge has each of ``lanes``."""
    from platoon_ros.untrusted import read_text

    read_text(net, "road.net", max_bytes=MAX_NET_BYTES)  # exists, regular, bounded, UTF-8
    import sumolib

    try:
        graph = sumolib.net.readNet(str(net), withInternal=False)
    except Exception as err:  # noqa: BLE001 - sumolib's XML reader raises whatever its parser raises
        raise NetError(
            f"road.net {show_path(net)}: not a SUMO network ({type(err).__name__}: {show(str(err))})"
        ) from None
    edges: list[Any] = []
    for n, eid in enumerate(route):
        if not graph.hasEdge(eid):
            raise NetError(f"road.route[{n}] = {show(eid)}: no such edge in {show_path(net)}")
        e = graph.getEdge(eid)
        if max(lanes) >= e.getLaneNumber():
            raise NetError(f"road.lanes = {list(lanes)}: edge {show(eid)} has {e.getLaneNumber()} lane(s)")
        if edges and e not in edges[-1].getOutgoing():
            raise NetError(f"road.route[{n}] = {show(eid)}: not reachable from {show(route[n - 1])}")
        edges.append(e)
    return Road(
        Path(net),
        tuple(route),
        tuple(float(e.getLength()) for e in edges),
        tuple(int(e.getLaneNumber()) for e in edges),
        loop=False,
    )
