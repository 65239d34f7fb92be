# The same ring with vehicle 1 driven by FollowerStopper (Stern et al. 2018), v_des = 3 m/s: below
# the human drivers' equilibrium speed (3.45 m/s), as the field experiment set v_des near the mean speed.
name: ring_wave_follower_stopper
description: 'Ring-road wave: 21 IDM vehicles and one FollowerStopper (v_des = 3 m/s) on a 230 m ring'
road: {type: ring, length: 230.0}
vehicles:
  count: 22
  length: 5.0
  overrides:
    - ids: [1]
      model: {type: follower_stopper, v_des: 3.0}
model: {type: idm, v0: 30.0, T: 1.0, s0: 2.0, a_max: 1.0, decel: 1.5, delta: 4.0}
leader: {type: ring_follow}
initial:
  headway: 10.454545454545455
  perturbation: {position: [0.0, 1.0], velocity: [0.0, 0.0], seed: 1}
# At t = 200 s vehicle 12 brakes at 1.5 m/s^2 for 2 s, to a stop: the wave the automated car must dissipate.
disturbances:
  - {time: 200.0, vehicle: 12, acceleration: -1.5, duration: 2.0}
simulation: {dt: 0.1, duration: 600.0}
