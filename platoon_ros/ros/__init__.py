"""The distributed ROS 2 runtime: a world node, one node per vehicle, and a launcher.

``world_node`` owns physics, disturbances and the channel; ``vehicle_node`` runs one
vehicle's controller; ``launcher.run`` starts them as separate OS processes on a
private ROS domain and waits for the run to end. See README "The ROS 2 runtime".
"""
