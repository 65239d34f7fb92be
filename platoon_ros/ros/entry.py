"""Console-script entry points (``world_node``, ``vehicle_node``) that catch a stop request from
the very first instant.

Importing rclpy and numpy takes a noticeable time; a SIGINT/SIGTERM that arrives meanwhile
(a launcher stopping a run that is still starting) would otherwise be a KeyboardInterrupt
traceback or a silent death before the bag exists. ``guard`` records such signals with
nothing but the standard library; ``runtime.StopFlag.install`` takes them over.

This module is a leaf (standard library only): the node modules import ``guard`` from here
and ``runtime`` reads ``EARLY``. So the console scripts run a node module as a program, as
``python -m platoon_ros.ros.world_node`` does (the launcher's way), rather than import it.
"""

from __future__ import annotations

import runpy
import signal

EARLY: list[int] = []


def _remember(signum, _frame) -> None:
    EARLY.append(signum)


def guard() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _remember)


def _run(module: str) -> None:
    guard()
    runpy.run_module(module, run_name="__main__", alter_sys=True)  # ends in the module's sys.exit(main())


def world() -> None:
    _run("platoon_ros.ros.world_node")


def vehicle() -> None:
    _run("platoon_ros.ros.vehicle_node")
