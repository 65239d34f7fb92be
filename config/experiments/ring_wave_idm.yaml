# Ring-road wave (Sugiyama et al. 2008): 22 IDM drivers on a 230 m ring. T = 1 s as in FLOW's ring
# benchmark (with T = 1.5 s the linearised ring grows only at about 0.001/s).
name: ring_wave_idm
description: 'Ring-road wave: 22 IDM vehicles (T = 1 s) on a 230 m ring, no automation'
road: {type: ring, length: 230.0}
vehicles: {count: 22, length: 5.0}
model: {type: idm, v0: 30.0, T: 1.0, s0: 2.0, a_max: 1.0, decel: 1.5, delta: 4.0}
leader: {type: ring_follow}
initial:
  headway: 10.454545454545455
  perturbation: {position: [0.0, 1.0], velocity: [0.0, 0.0], seed: 1}
# At t = 200 s vehicle 12 brakes at 1.5 m/s^2 for 2 s, to a stop: the wave the automated car must dissipate.
disturbances:
  - {time: 200.0, vehicle: 12, acceleration: -1.5, duration: 2.0}
simulation: {dt: 0.1, duration: 600.0}
