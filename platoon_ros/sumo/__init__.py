"""SUMO as the world: the platoon's kinematics advanced by SUMO (``world.engine: sumo``).

``binaries`` finds SUMO and imports libsumo/traci; ``net`` builds the networks and route files;
``world`` is the step kernel's world engine (``model.kernel.InternalWorld``'s SUMO twin);
``sensed`` gives a vehicle whose SUMO leader is not its platoon predecessor (a cut-in) the
sensed predecessor. docs/design/sumo-world.md.
"""
