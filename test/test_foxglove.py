"""``platoon run ... --foxglove``: a websocket client subscribes over the Foxglove protocol and decodes the run."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import subprocess

import numpy as np
import pytest
from conftest import CONFIG, PAPER, REPO, VENV_BIN, platoon_cli

from platoon_ros import bag
from platoon_ros.model.platoon import headways

PLATOON = str(VENV_BIN / "platoon")
SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30's server speaks
MESSAGE_DATA = 0x01


async def _collect(url: str, topics: list[str], last_step: int, timeout: float = 60.0) -> dict[str, list[dict]]:
    """Subscribe to ``topics``; return the decoded JSON messages of each until the state of ``last_step``."""
    import websockets

    got: dict[str, list[dict]] = {t: [] for t in topics}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        channels = {}
        while not all(t in channels for t in topics):
            msg = json.loads(await asyncio.wait_for(ws.recv(), timeout))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert channels["/platoon/state"]["encoding"] == "json"
        subs = {i: t for i, t in enumerate(topics, 1)}
        await ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()],
                }
            )
        )
        while True:
            frame = await asyncio.wait_for(ws.recv(), timeout)
            if not isinstance(frame, bytes):
                continue
            op, sub_id, _log_time = struct.unpack_from("<BIQ", frame, 0)
            assert op == MESSAGE_DATA
            message = json.loads(frame[13:])
            got[subs[sub_id]].append(message)
            if subs[sub_id] == "/platoon/state" and message["step"] >= last_step:
                return got


def _serve(args: list[str]) -> tuple[subprocess.Popen, str]:
    env_extra = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    import os

    p = subprocess.Popen(
        [PLATOON, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ | env_extra
    )
    line = p.stdout.readline()
    m = re.search(r"ws://127\.0\.0\.1:\d+", line)
    if not m:
        p.kill()
        raise AssertionError(f"no loopback URL printed: {line!r} {p.communicate()[1]!r}")
    return p, m.group(0)


def _check_states(states: list[dict], out, steps: int):
    run = bag.read_run(out)
    assert [m["step"] for m in states] == list(range(steps + 1))  # every step, in order
    h = headways(run.position, run.scenario.road.length)
    # JSON numbers round-trip doubles exactly, so the live view carries the bag's bits
    np.testing.assert_array_equal(np.array([m["headway"] for m in states], dtype=float), h)
    np.testing.assert_array_equal(np.array([m["velocity"] for m in states]), run.velocity)
    # time is j dt live and whole nanoseconds in the bag: equal to rounding only
    np.testing.assert_allclose([m["time"] for m in states], run.time, rtol=0, atol=1e-12)


def test_inprocess_run_streams_every_state_and_event(tmp_path):
    out = tmp_path / "bag"
    p, url = _serve(
        [
            "run",
            str(PAPER / "sim1_1_ovm_a0p4.yaml"),
            "--backend",
            "inprocess",
            "--out",
            str(out),
            "--foxglove",
            "0",
            "--foxglove-rate",
            "40",
        ]
    )
    try:
        got = asyncio.run(_collect(url, ["/platoon/state", "/platoon/events"], 600))
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, stderr
    assert "streamed 601 states" in stdout
    _check_states(got["/platoon/state"], out, 600)
    run = bag.read_run(out)
    collisions = [(e["step"], e["vehicle_id"]) for e in got["/platoon/events"]]
    assert collisions and collisions == [(e["step"], e["vehicle_id"]) for e in run.events if e["kind"] == "collision"]


@pytest.mark.parametrize("namespace", [[], ["--namespace", "live1"]], ids=["root", "namespaced"])
def test_ros_run_is_bridged_to_foxglove(tmp_path, namespace):
    """Namespaced, the bridge listens under /live1 (the run's topics are /live1/world/states ...)."""
    out = tmp_path / "bag"
    p, url = _serve(
        [
            "run",
            str(CONFIG / "ring_povm.yaml"),
            "--backend",
            "ros",
            "--out",
            str(out),
            "--set",
            "simulation.duration=3",
            "--foxglove",
            "0",
            "--no-progress",
            *namespace,
        ]
    )
    try:
        got = asyncio.run(_collect(url, ["/platoon/state"], 30))
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, stderr
    assert "forwarded 31 states" in stdout
    _check_states(got["/platoon/state"], out, 30)
    assert bag.read_run(out).namespace == ("/live1" if namespace else "/")


def test_layout_file_is_the_generated_one_and_plots_our_channels():
    from platoon_ros.live import EVENTS_TOPIC, STATE_TOPIC, layout_json

    text = (REPO / "config" / "foxglove_layout.json").read_text()
    assert text == layout_json()
    layout = json.loads(text)
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(layout["content"])
    plots = [p for p in panels if p["panelType"] == "Plot"]
    values = {s["value"] for p in plots for s in p["config"]["paths"]}
    assert f"{STATE_TOPIC}.headway[0]" in values and f"{STATE_TOPIC}.velocity[11]" in values
    assert any(p["config"].get("topicPath") == EVENTS_TOPIC for p in panels if p["panelType"] == "RawMessages")


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--foxglove", "notaport"], "not a port"),
        (["--foxglove", "70000"], "0..65535"),
        (["--foxglove", "0", "--foxglove-rate", "0"], "--foxglove-rate"),
    ],
)
def test_bad_foxglove_options(tmp_path, args, needle):
    r = platoon_cli(
        "run", str(CONFIG / "ring_povm.yaml"), "--backend", "inprocess", "--out", str(tmp_path / "o"), *args
    )
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
