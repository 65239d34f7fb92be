"""What every benchmark section shares: paths, timing statistics, the ROS environment of a child.

Every measurement is a :class:`Measurement`: a median over repeats (these machines are shared
and noisy, so single numbers are not trusted), with the raw samples kept in the JSON.
"""

from __future__ import annotations

import os
import statistics
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
PYTHON = sys.executable  # the venv's python: its bootstrapper sets LD_LIBRARY_PATH for ROS


class BenchError(Exception):
    """A benchmark cannot run as asked; ``str(err)`` is one line."""


@dataclass
class Measurement:
    """One row of the results table. ``value`` is the median of ``samples``."""

    key: str  # stable id, e.g. "floor.rclpy_round_trip"
    section: str
    label: str
    value: float | None
    unit: str
    samples: list[float] = field(default_factory=list)
    note: str = ""
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def median(samples: list[float]) -> float | None:
    return statistics.median(samples) if samples else None


def measurement(
    key: str, section: str, label: str, samples: list[float], unit: str, note: str = "", **extra
) -> Measurement:
    return Measurement(key, section, label, median(samples), unit, [float(s) for s in samples], note, extra)


def unavailable(key: str, section: str, label: str, unit: str, reason: str) -> Measurement:
    """A row that could not be measured in this run, saying why."""
    return Measurement(key, section, label, None, unit, [], f"not measured: {reason}")


def ros_env(domain_id: int) -> dict[str, str]:
    """A child's environment: its own ROS domain, discovery on loopback only."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    return env


def acquire_domain():
    """A ROS domain id nobody else on this machine uses (the runtime's allocator), as a lease."""
    from platoon_ros.ros import domain

    return domain.acquire()
