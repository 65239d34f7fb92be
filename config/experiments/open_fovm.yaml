# Table 1 extended: F-OVM, (a, b) = (0.8, 0.4) on the paper's sinusoidal open road (triangular V, v0 = 15 m/s,
# amplitude 5 m/s, period 10 s). `platoon experiments` adds each impairment to this file.
name: open_fovm
description: 'Open road, sinusoidal leader (p = 10 s): F-OVM, (a, b) = (0.8, 0.4)'
road: {type: open}
vehicles: {count: 10, length: 5.0}
model: {type: fovm, a: 0.8, b: 0.4}
optimal_velocity: {type: triangular, v_max: 30.0, rho_c: 0.13513513513513514, rho_max: 0.7142857142857143}
leader: {type: sinusoid, v0: 15.0, amplitude: 5.0, period: 10.0}
initial:
  headway: 22.0
  perturbation: {position: [0.0, 0.0], velocity: [0.0, 0.0], seed: 1}
simulation: {dt: 0.1, duration: 60.0}
