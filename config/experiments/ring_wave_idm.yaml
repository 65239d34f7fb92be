# Ring-road wave (Sugiyama et al. 2008): 22 IDM drivers on a 230 m ring. T = 1 s as in FLOW's ring
# benchmark (with T = 1.5 s the linearised ring grows only at about 0.001/s). The uniform flow is
# linearly unstable (about 0.024/s), so the 0..1 m initial perturbation grows into a stop-and-go wave by
# itself, formed by about 250 s: no braking is needed. The control run of the ring-wave experiment.
name: ring_wave_idm
description: 'Ring-road wave: 22 IDM vehicles (T = 1 s) on a 230 m ring, no automation'
road: {type: ring, length: 230.0}
vehicles: {count: 22, length: 5.0}
model: {type: idm, v0: 30.0, T: 1.0, s0: 2.0, a_max: 1.0, decel: 1.5, delta: 4.0}
leader: {type: ring_follow}
initial:
  headway: 10.454545454545455
  perturbation: {position: [0.0, 1.0], velocity: [0.0, 0.0], seed: 1}
simulation: {dt: 0.1, duration: 700.0}
