# A three-lane straight highway in SUMO (docs/guide/sumo.md): the platoon in the right lane,
# SUMO's human drivers in the other two at world.traffic_flow vehicles per hour, lane changes
# allowed, so some cut in between platoon vehicles. The leader follows the sinusoid.
name: sumo_highway
description: 'P-OVM platoon on a SUMO three-lane highway among background traffic (cut-ins)'
world: {engine: sumo, traffic_flow: 4800, cut_in_policy: fallback}
road: {type: sumo, net: sumo_highway.net.xml, route: [entry, hw], lanes: [0]}
vehicles: {count: 8, length: 5.0}
model: {type: povm, a: 1.0}
optimal_velocity: {type: triangular}
leader: {type: sinusoid, v0: 15.0, amplitude: 3.0, period: 20.0}
initial:
  headway: 35.0
  perturbation: {position: [0.0, 1.0], velocity: [0.0, 0.5], seed: 1}
simulation: {dt: 0.1, duration: 60.0}
