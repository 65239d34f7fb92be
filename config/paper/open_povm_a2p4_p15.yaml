# Open road, sinusoidal leader: POVM, a = 2.4, period 15 s (figures 31-34, Table 1)
name: open_povm_a2p4_p15
description: 'Open road, sinusoidal leader: POVM, a = 2.4, period 15 s (figures 31-34,
  Table 1)'
road: {type: open}
vehicles: {count: 10, length: 5.0}
model: {type: povm, a: 2.4}
optimal_velocity: {type: triangular, v_max: 30.0, rho_c: 0.13513513513513514, rho_max: 0.7142857142857143}
leader: {type: sinusoid, v0: 15.0, amplitude: 5.0, period: 15.0}
initial:
  headway: 22.0
  perturbation:
    position: [0.0, 0.0]
    velocity: [0.0, 0.0]
    seed: 1
simulation: {dt: 0.1, duration: 60.0}
