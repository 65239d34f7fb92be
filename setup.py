"""platoon_ros: an ament_python package (pip- and colcon-installable)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "platoon_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["platoon_ros", "platoon_ros.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/paper", glob("config/paper/*.yaml")),
        ("share/" + package_name + "/config/experiments", glob("config/experiments/*.yaml")),
        ("share/" + package_name + "/msg", glob("msg_schemas/msg/*.msg")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="platoon_ros developers",
    maintainer_email="platoon-ros@example.com",
    description="Look-to-the-leader platoon control as ROS 2 software",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "platoon = platoon_ros.cli:main_exit",
            "vehicle_node = platoon_ros.ros.entry:vehicle",
            "world_node = platoon_ros.ros.entry:world",
        ],
        # controllers (model.type); a user's package registers its own in this group
        "platoon_ros.controllers": [
            "ovm = platoon_ros.model.controllers.ovm:OVM",
            "povm = platoon_ros.model.controllers.povm:POVM",
            "tovm = platoon_ros.model.controllers.tovm:TOVM",
            "fovm = platoon_ros.model.controllers.fovm:FOVM",
            "idm = platoon_ros.model.controllers.idm:IDM",
            "acc = platoon_ros.model.controllers.acc:ACC",
            "cacc_ploeg = platoon_ros.model.controllers.cacc_ploeg:CACCPloeg",
            "cacc_path = platoon_ros.model.controllers.cacc_path:CACCPath",
            "follower_stopper = platoon_ros.model.controllers.follower_stopper:FollowerStopper",
        ],
    },
)
