# Simulation 1.2: T-OVM on the ring, (a, b) = (1.0, 0.2) (figures 21-22)
name: sim1_2_tovm_a1p0_b0p2
description: 'Simulation 1.2: T-OVM on the ring, (a, b) = (1.0, 0.2) (figures 21-22)'
road: {type: ring, length: 264.0}
vehicles: {count: 12, length: 5.0}
model: {type: tovm, a: 1.0, b: 0.2}
optimal_velocity: {type: cosine, h_min: 7.0, h_max: 37.0, v_max: 20.0}
leader: {type: ring_follow}
initial:
  headway: 22.0
  perturbation:
    position: [0.0, 5.0]
    velocity: [0.0, 5.0]
    seed: 1
simulation: {dt: 0.1, duration: 60.0}
