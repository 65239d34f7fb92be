# Open road, sinusoidal leader, T-OVM with a 0.3 s delay on the leader link and a brake event.
name: open_tovm_delay
road: {type: open}
vehicles: {count: 10, length: 5.0}
model: {type: tovm, a: 0.6, b: 0.6}
optimal_velocity: {type: triangular, v_max: 30.0, rho_c: 0.13513513513513514, rho_max: 0.7142857142857143}
leader: {type: sinusoid, v0: 15.0, amplitude: 5.0, period: 10.0}
initial: {headway: 22.0}
simulation: {dt: 0.1, duration: 60.0}
network:
  leader: {delay: 0.3, jitter: 0.0, loss: 0.0}
  predecessor: {delay: 0.0, jitter: 0.0, loss: 0.0}
disturbances:
  - {time: 20.0, vehicle: 6, set_velocity: 5.0}
