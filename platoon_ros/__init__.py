"""platoon_ros: the look-to-the-leader platoon models of Hui & Zhang as ROS 2 software.

The math (``platoon_ros.model``) is pure numpy and ROS-free; the in-process engine
(``platoon_ros.engine``) and the ROS nodes (``platoon_ros.ros``) both call it.
"""

__version__ = "0.1.0"

# The Python API (platoon_ros.api), importable from here too; loaded on first use so that
# `import platoon_ros` stays light (no numpy, no rclpy).
API = (
    "Run",
    "Sweep",
    "load_scenario",
    "run",
    "read_run",
    "analyze",
    "stability",
)  # not sweep: platoon_ros.sweep is the subpackage


def __getattr__(name: str):
    if name in API:
        from platoon_ros import api

        return getattr(api, name)
    raise AttributeError(f"module 'platoon_ros' has no attribute {name!r}")
