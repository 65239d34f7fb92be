"""``world_node``: the world of a run (the package ``platoon_ros.ros.world``), as a program.

world_node --ros-args -p scenario_file:=config/ring_povm.yaml -p bag_dir:=runs/x
python -m platoon_ros.ros.world_node --ros-args --params-file world.yaml
"""

from __future__ import annotations

if __name__ == "__main__":  # started as a program: hold on to a stop request during start-up
    from platoon_ros.ros.entry import guard

    guard()

from platoon_ros.ros.world.intake import DISTURB_TOPIC  # noqa: E402,F401
from platoon_ros.ros.world.main import PARAMETERS, RANGES, declare_parameters, main, main_exit  # noqa: E402,F401
from platoon_ros.ros.world.node import WorldNode  # noqa: E402,F401

if __name__ == "__main__":
    main_exit()
