"""An example platoon_ros controller plugin: the full velocity difference model."""
