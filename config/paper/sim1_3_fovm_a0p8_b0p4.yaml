# Simulation 1.3: FOVM on the ring, (a, b) = (0.8, 0.4) (figures add1-add2)
name: sim1_3_fovm_a0p8_b0p4
description: 'Simulation 1.3: FOVM on the ring, (a, b) = (0.8, 0.4) (figures add1-add2)'
road: {type: ring, length: 264.0}
vehicles: {count: 12, length: 5.0}
model: {type: fovm, a: 0.8, b: 0.4}
optimal_velocity: {type: cosine, h_min: 7.0, h_max: 37.0, v_max: 20.0}
leader: {type: ring_follow}
initial:
  headway: 22.0
  perturbation:
    position: [0.0, 5.0]
    velocity: [0.0, 5.0]
    seed: 1
simulation: {dt: 0.1, duration: 60.0}
