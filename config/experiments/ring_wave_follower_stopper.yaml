# The same ring; vehicle 1 is an IDM driver until t = 400 s, when the drivers' own wave has formed, and
# then engages FollowerStopper (Stern et al. 2018), as the field experiment engaged its automated car.
# v_des as Stern et al. chose it, from the measured mean speed of the wave: `platoon experiments`
# sets it to the control run's (ring_wave_idm) mean speed over [300, 400) s, rounded to 0.01 m/s:
# 2.31 m/s, the value given here.
name: ring_wave_follower_stopper
description: 'Ring-road wave: 22 IDM vehicles on a 230 m ring; vehicle 1 engages FollowerStopper at 400 s'
road: {type: ring, length: 230.0}
vehicles:
  count: 22
  length: 5.0
  overrides:
    - ids: [1]
      model: {type: follower_stopper, v_des: 2.31}
      from_time: 400.0
model: {type: idm, v0: 30.0, T: 1.0, s0: 2.0, a_max: 1.0, decel: 1.5, delta: 4.0}
leader: {type: ring_follow}
initial:
  headway: 10.454545454545455
  perturbation: {position: [0.0, 1.0], velocity: [0.0, 0.0], seed: 1}
simulation: {dt: 0.1, duration: 700.0}
