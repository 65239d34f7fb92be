"""platoon_ros: the look-to-the-leader platoon models of Hui & Zhang as ROS 2 software.

The math (``platoon_ros.model``) is pure numpy and ROS-free; the in-process engine
(``platoon_ros.engine``) and the ROS nodes (``platoon_ros.ros``) both call it.
"""

__version__ = "0.1.0"
