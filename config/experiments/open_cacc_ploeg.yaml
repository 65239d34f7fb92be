# Table 1 extended: Ploeg CACC, h = 1 s (22 m headway at 15 m/s) on the paper's sinusoidal open road (triangular V, v0 = 15 m/s,
# amplitude 5 m/s, period 10 s). `platoon experiments` adds each impairment to this file.
name: open_cacc_ploeg
description: 'Open road, sinusoidal leader (p = 10 s): Ploeg CACC, h = 1 s (22 m headway at 15 m/s)'
road: {type: open}
vehicles: {count: 10, length: 5.0}
model: {type: cacc_ploeg, h: 1.0, kp: 0.2, kd: 0.7}
optimal_velocity: {type: triangular, v_max: 30.0, rho_c: 0.13513513513513514, rho_max: 0.7142857142857143}
leader: {type: sinusoid, v0: 15.0, amplitude: 5.0, period: 10.0}
initial:
  headway: 22.0
  perturbation: {position: [0.0, 0.0], velocity: [0.0, 0.0], seed: 1}
simulation: {dt: 0.1, duration: 60.0}
