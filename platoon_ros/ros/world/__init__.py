"""The world node as a small package: the step kernel's driver on the ROS graph.

- ``node``: wiring (publishers, subscriptions), the step as the kernel orders it;
- ``main``: ``main`` (build, run, summarise however the run ends);
- ``parameters``: the ROS parameters, their descriptors and ranges, and the one that applies while the run goes;
- ``collect``: the commands of a step (lockstep, realtime);
- ``intake``: everything the world takes from the network, bounded and checked;
- ``disturb``: ``/world/disturb`` requests, queued and applied at the next step;
- ``liveness``: vehicle processes, kills, stalls, restarts, identity;
- ``graph``: waits before step 0 and after the last step;
- ``reporting``: events, collisions, progress, the summary;
- ``recording``: the run's bag;
- ``outcome``: exit statuses and failures.

``python -m platoon_ros.ros.world_node`` (and the ``world_node`` console script) runs it.
"""
