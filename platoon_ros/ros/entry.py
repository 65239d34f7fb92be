"""Console-script entry points that catch a stop request from the very first instant.

Importing rclpy and numpy takes a noticeable time; a SIGINT/SIGTERM that arrives meanwhile
(a launcher stopping a run that is still starting) would otherwise be a KeyboardInterrupt
traceback or a silent death before the bag exists. ``guard`` records such signals with
nothing but the standard library; ``runtime.StopFlag.install`` takes them over.
"""

from __future__ import annotations

import signal
import sys

EARLY: list[int] = []


def _remember(signum, _frame) -> None:
    EARLY.append(signum)


def guard() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _remember)


def world() -> None:
    guard()
    from platoon_ros.ros.world_node import main

    sys.exit(main())


def vehicle() -> None:
    guard()
    from platoon_ros.ros.vehicle_node import main

    sys.exit(main())
