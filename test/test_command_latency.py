"""Command latency statistics (the world's run summary and custom_data) and the summarised id
lists of messages about many vehicles. The ROS runs that report them are in test_ros_runtime.py."""

from __future__ import annotations

import math

from platoon_ros.errors import show_ids
from platoon_ros.ros.world.latency import CommandLatency


def test_latency_percentiles_by_hand():
    lat = CommandLatency(capacity=10)
    for ms in (5.0, 1.0, 4.0, 2.0, 3.0):  # out of order: the statistics sort
        lat.add(ms / 1e3)
    s = lat.summary()
    # linear percentiles of 1..5: p50 the middle value, p99 = 4 + 0.96 * (5 - 4)
    assert s["count"] == 5
    assert math.isclose(s["p50_ms"], 3.0) and math.isclose(s["p99_ms"], 4.96) and math.isclose(s["max_ms"], 5.0)
    assert lat.custom_data() == {
        "command_latency_count": "5",
        "command_latency_p50_ms": "3.000",
        "command_latency_p99_ms": "4.960",
        "command_latency_max_ms": "5.000",
    }


def test_latency_without_commands_and_past_capacity():
    lat = CommandLatency(capacity=2)
    assert lat.summary() == {"count": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    assert lat.custom_data()["command_latency_p99_ms"] == ""
    for ms in (1.0, 2.0, 9.0):  # the third is past (steps + 1) x N: not kept
        lat.add(ms / 1e3)
    assert lat.summary()["count"] == 2 and math.isclose(lat.summary()["max_ms"], 2.0)


def test_few_ids_are_listed_and_many_summarised():
    assert show_ids([3, 7]) == "[3, 7]"
    assert show_ids(range(1, 9)) == "[1, 2, 3, 4, 5, 6, 7, 8]"
    text = show_ids(range(1, 1001))
    assert text == "[1, 2, 3, 4, 5, 6, 7, 8, ...] (1000 in all)"
    assert "999" not in text
