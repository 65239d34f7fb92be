"""Console-script entry points ``world_node`` and ``vehicle_node`` (setup.py).

Each installs the early stop guard (:mod:`platoon_ros.ros.entry`) before it imports the
node module, whose rclpy and numpy imports take a noticeable time.
"""

from __future__ import annotations

import sys

from platoon_ros.ros.entry import guard


def world() -> None:
    guard()
    from platoon_ros.ros.world_node import main

    sys.exit(main())


def vehicle() -> None:
    guard()
    from platoon_ros.ros.vehicle_node import main

    sys.exit(main())
