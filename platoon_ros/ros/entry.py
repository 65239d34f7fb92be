"""Catch a stop request from the very first instant of a node process (a leaf: standard library only).

Importing rclpy and numpy takes a noticeable time; a SIGINT/SIGTERM that arrives meanwhile
(a launcher stopping a run that is still starting) would otherwise be a KeyboardInterrupt
traceback or a silent death before the bag exists. ``guard`` records such signals with
nothing but the standard library; ``runtime.StopFlag.install`` takes them over.

The node modules import ``guard`` from here and ``runtime`` reads ``EARLY``, so this module
imports nothing of platoon_ros: the console scripts that start the nodes are in
:mod:`platoon_ros.ros.scripts`.
"""

from __future__ import annotations

import signal

EARLY: list[int] = []


def _remember(signum, _frame) -> None:
    EARLY.append(signum)


def guard() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _remember)
