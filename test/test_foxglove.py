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
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")  # the protocol's old name and the SDK's
MESSAGE_DATA = 0x01


def _decoder(channel: dict):
    """A decoder for an advertised channel, built only from what was advertised: json.loads for
    json; for cdr + ros2msg mcap-ros2-support's (what Foxglove's panels do) for the world's topics,
    rosbags' CDR deserializer, its types parsed from the schema text, for /clock and the vehicles'."""
    if channel["encoding"] == "json":
        return json.loads
    assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
    if channel["topic"] == "/clock" or channel["topic"].startswith("/vehicle_"):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
        return lambda data: store.deserialize_cdr(bytes(data), channel["schemaName"])
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=channel["schemaName"], encoding="ros2msg", data=channel["schema"].encode())
    return DecoderFactory().decoder_for("cdr", schema)


def _step_of(topic: str):
    """The step a decoded message belongs to (dt = 0.1 s in the scenarios used here)."""
    if topic == "/platoon/state":
        return lambda m: m["step"]
    if topic == "/clock":
        return lambda m: round((m.clock.sec * 10**9 + m.clock.nanosec) / 10**8)
    if topic == "/world/states" or topic.startswith("/vehicle_"):
        return lambda m: m.step
    return None


async def _collect(
    url: str, topics: list[str], last_step: int, timeout: float = 60.0, subprotocol: str = SUBPROTOCOLS[0]
) -> dict[str, list]:
    """Subscribe to ``topics``; return (log_time, decoded message) of each until the state of ``last_step``."""
    import websockets

    got: dict[str, list] = {t: [] for t in topics}
    got["channels"] = channels = {}
    async with websockets.connect(url, subprotocols=[subprotocol]) as ws:
        assert ws.subprotocol == subprotocol
        while not all(t in channels for t in topics):
            msg = json.loads(await asyncio.wait_for(ws.recv(), timeout))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert channels["/platoon/state"]["encoding"] == "json"
        decoders = {t: _decoder(channels[t]) for t in topics}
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
            op, sub_id, log_time = struct.unpack_from("<BIQ", frame, 0)
            assert op == MESSAGE_DATA
            topic = subs[sub_id]
            message = decoders[topic](frame[13:])
            got[topic].append((log_time, message))
            steps = {t: _step_of(t) for t in topics if _step_of(t) is not None}
            if all(got[t] and step(got[t][-1][1]) >= last_step for t, step in steps.items()):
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


def _stream(args: list[str], topics: list[str], count: int, subprotocol: str, timeout: float) -> tuple[dict, str]:
    """``platoon ARGS`` serving the live view, ``count`` messages of ``topics`` collected from it, and
    the process's stdout once it exits with status 0 (killed if the collection fails)."""
    p, url = _serve(args)
    try:
        got = asyncio.run(_collect(url, topics, count, subprotocol=subprotocol))
        stdout, stderr = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, stderr
    return got, stdout


def _check_states(stamped: list, out, steps: int):
    run = bag.read_run(out)
    states = [m for _t, m in stamped]
    # stamped in sim time: the bag's own stamps (the frame's log time)
    assert [t for t, _m in stamped] == [round(x * 1e9) for x in run.time]
    assert [m["step"] for m in states] == list(range(steps + 1))  # every step, in order
    h = headways(run.position, run.scenario.road.length)
    # JSON numbers round-trip doubles exactly, so the live view carries the bag's bits
    np.testing.assert_array_equal(np.array([m["headway"] for m in states], dtype=float), h)
    np.testing.assert_array_equal(np.array([m["velocity"] for m in states]), run.velocity)
    # time is j dt live and whole nanoseconds in the bag: equal to rounding only
    np.testing.assert_allclose([m["time"] for m in states], run.time, rtol=0, atol=1e-12)


ROS_TOPICS = {
    "/world/states": "platoon_msgs/msg/PlatoonState",
    "/world/events": "platoon_msgs/msg/WorldEvent",
    "/world/scenario": "std_msgs/msg/String",
}


def _check_ros_channels(got: dict, out, namespace: str = "") -> None:
    """The ros2msg channels: advertised with the bag's schemas, decoded from what was advertised,
    equal to the bag (read by rosbags), stamped with the bag's sim times. A run in ``namespace``
    records ``namespace + topic``; the view's channels keep the root names."""
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as reader:
        recorded = {t: [] for t in ROS_TOPICS}
        for c, t, raw in reader.messages():
            name = c.topic.removeprefix(namespace)
            if name in recorded:
                recorded[name].append((t, reader.deserialize(raw, c.msgtype)))
        schemas = {c.topic.removeprefix(namespace): c.msgdef.data for c in reader.connections}
    for topic, msgtype in ROS_TOPICS.items():
        if topic not in got:
            continue
        channel = got["channels"][topic]
        assert (channel["schemaName"], channel["schemaEncoding"], channel["encoding"]) == (msgtype, "ros2msg", "cdr")
        assert channel["schema"] == schemas[topic]  # the bag's own definition, dependencies included
        live, want = got[topic], recorded[topic]
        assert [t for t, _m in live] == [t for t, _m in want], topic
        if topic == "/world/states":
            assert [m.step for _t, m in live] == [m.step for _t, m in want]
            np.testing.assert_array_equal([m.position for _t, m in live], [m.position for _t, m in want])
            np.testing.assert_array_equal([m.velocity for _t, m in live], [m.velocity for _t, m in want])
        elif topic == "/world/events":
            fields = ("step", "category", "kind", "vehicle_id", "value", "detail")
            assert [[getattr(m, f) for f in fields] for _t, m in live] == [
                [getattr(m, f) for f in fields] for _t, m in want
            ]
        else:
            assert [m.data for _t, m in live] == [m.data for _t, m in want]


@pytest.mark.parametrize("subprotocol", SUBPROTOCOLS)
def test_inprocess_run_streams_every_state_and_event(tmp_path, subprotocol):
    out = tmp_path / "bag"
    args = [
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
    got, stdout = _stream(args, ["/platoon/state", *ROS_TOPICS], 600, subprotocol, timeout=60)
    assert "streamed 601 states" in stdout
    _check_states(got["/platoon/state"], out, 600)
    assert [(e.step, e.kind) for _t, e in got["/world/events"]] and all(
        e.kind == "collision" for _t, e in got["/world/events"]
    )
    _check_ros_channels(got, out)


def test_a_client_offering_neither_subprotocol_is_refused():
    import websockets

    from platoon_ros.live import LiveView

    view = LiveView(0)
    try:

        async def connect(offer):
            async with websockets.connect(view.url, subprotocols=offer):
                pass

        for offer in (["foxglove.websocket.v2"], None):
            with pytest.raises(websockets.exceptions.InvalidStatus, match="HTTP 400"):
                asyncio.run(connect(offer))
    finally:
        view.close(0)


@pytest.mark.parametrize(
    ("namespace", "subprotocol"),
    [([], SUBPROTOCOLS[0]), (["--namespace", "live1"], SUBPROTOCOLS[1])],
    ids=["root", "namespaced"],
)
def test_ros_run_is_bridged_to_foxglove(tmp_path, namespace, subprotocol):
    """Each subprotocol; namespaced, the bridge listens under /live1 (the run's topics are /live1/world/states ...)."""
    out = tmp_path / "bag"
    args = [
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
        # time for the bridge's on-demand readers to discover the vehicles' writers before step 0
        "--hold-start",
        "3",
        *namespace,
    ]
    vehicles = [f"/vehicle_{k}/{leaf}" for k in range(1, 13) for leaf in ("position", "cmd")]
    topics = ["/platoon/state", "/world/states", "/world/scenario", "/clock", *vehicles]
    got, stdout = _stream(args, topics, 30, subprotocol, timeout=120)
    assert "forwarded 31 states" in stdout
    _check_states(got["/platoon/state"], out, 30)
    assert bag.read_run(out).namespace == ("/live1" if namespace else "/")
    _check_ros_channels(got, out, "/live1" if namespace else "")
    _check_vehicle_channels(got, out, "/live1" if namespace else "")


VEHICLE_TOPICS = {"position": "platoon_msgs/msg/VehicleState", "cmd": "platoon_msgs/msg/AccelerationCommand"}


def _fields(m) -> tuple:
    """Every field of a VehicleState, AccelerationCommand or Clock, as plain values."""
    if hasattr(m, "clock"):
        return (m.clock.sec, m.clock.nanosec)
    stamp = (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id)
    if hasattr(m, "mode"):
        return (*stamp, m.vehicle_id, m.step, m.acceleration, m.mode)
    return (*stamp, m.vehicle_id, m.position, m.velocity, m.acceleration, m.command, m.step)


def _check_vehicle_channels(got: dict, out, namespace: str) -> None:
    """/clock and each vehicle's broadcast and command: advertised with the bag's schemas (ros2msg),
    decoded by rosbags from the advertised text, each message equal, field for field and stamp for
    stamp (sim time), to the bag's (read by rosbags' own reader); none lost from the first received
    through the run's last step (the bridge subscribes when the client does: a reader that discovers a
    vehicle's writer late misses its first commands, which is why the run holds 3 s before step 0)."""
    from rosbags.highlevel import AnyReader

    names = {"/clock": "/clock"}
    names.update(
        {f"{namespace}/vehicle_{k}/{leaf}": f"/vehicle_{k}/{leaf}" for k in range(1, 13) for leaf in VEHICLE_TOPICS}
    )
    with AnyReader([out]) as reader:
        recorded = {t: [] for t in names.values()}
        for c, t, raw in reader.messages(connections=[c for c in reader.connections if c.topic in names]):
            recorded[names[c.topic]].append((t, _fields(reader.deserialize(raw, c.msgtype))))
        schemas = {names[c.topic]: c.msgdef.data for c in reader.connections if c.topic in names}
    assert set(recorded) == set(schemas)  # the run's bag has every one of these topics
    for topic, want in recorded.items():
        channel = got["channels"][topic]
        msgtype = "rosgraph_msgs/msg/Clock" if topic == "/clock" else VEHICLE_TOPICS[topic.rsplit("/", 1)[1]]
        assert (channel["schemaName"], channel["schemaEncoding"], channel["encoding"]) == (msgtype, "ros2msg", "cdr")
        assert channel["schema"] == schemas[topic]
        live = [(t, _fields(m)) for t, m in got[topic]]
        assert live and live[0] in want, topic
        first = want.index(live[0])
        assert live == want[first : first + len(live)], topic
        assert live[-1] == want[-1], topic  # through the run's last step


def test_layout_for_the_runs_vehicle_count(tmp_path):
    """--foxglove-layout FILE: plots for each of the run's N vehicles, none beyond."""
    layout = tmp_path / "layout.json"
    r = platoon_cli(
        "run",
        str(CONFIG / "ring_povm.yaml"),
        "--backend",
        "inprocess",
        "--out",
        str(tmp_path / "o"),
        "--set",
        "vehicles.count=5",
        "--set",
        "road.length=110",
        "--foxglove",
        "0",
        "--foxglove-wait",
        "0",
        "--foxglove-rate",
        "1000",
        "--foxglove-layout",
        str(layout),
    )
    assert r.returncode == 0, r.stderr
    assert f"layout: {layout} (5 vehicles)" in r.stdout
    values = re.findall(r'"value": "/platoon/state\.velocity\[(\d+)\]"', layout.read_text())
    assert sorted(int(v) for v in values) == [0, 1, 2, 3, 4]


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


def test_vehicle_channels_are_bridged_only_while_a_client_subscribes():
    """The on-demand channels cost nothing unwatched: the bridge node has no reader on a vehicle's
    topic until a client subscribes to its channel, and none once the client unsubscribes (seen in
    the ROS graph, under the namespace)."""
    import time

    import websockets

    from platoon_ros.live import LiveView
    from platoon_ros.ros import domain
    from platoon_ros.ros.foxglove_bridge import BridgeThread

    def readers(node, topic: str) -> int:
        return len(node.get_subscriptions_info_by_topic(topic))

    def await_true(condition, what: str) -> None:
        deadline = time.monotonic() + 20
        while not condition():
            assert time.monotonic() < deadline, what
            time.sleep(0.02)

    view = LiveView(0, vehicles=3, clock=True)
    assert set(view.on_demand) == {"/clock"} | {f"/vehicle_{k}/{t}" for k in (1, 2, 3) for t in ("position", "cmd")}
    with domain.acquire() as lease:
        bridge = BridgeThread(view, lease.domain_id, "/od")
        bridge.start()
        node = bridge.node
        try:
            assert readers(node, "/od/world/states") == 1 and readers(node, "/od/vehicle_2/cmd") == 0

            async def client():
                async with websockets.connect(view.url, subprotocols=["foxglove.websocket.v1"]) as ws:
                    channels = {}
                    while "/vehicle_2/cmd" not in channels:
                        msg = json.loads(await asyncio.wait_for(ws.recv(), 20))
                        if msg["op"] == "advertise":
                            channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                    sub = {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels["/vehicle_2/cmd"]}]}
                    await ws.send(json.dumps(sub))
                    await asyncio.to_thread(await_true, lambda: readers(node, "/od/vehicle_2/cmd") == 1, "no reader")
                    assert readers(node, "/od/vehicle_1/cmd") == 0 and readers(node, "/clock") == 0
                    await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [7]}))
                    await asyncio.to_thread(await_true, lambda: readers(node, "/od/vehicle_2/cmd") == 0, "reader kept")

            asyncio.run(client())
        finally:
            bridge.stop()
            view.close(0)
