# Penetration rate: P-OVM vehicles mixed into OVM traffic on the paper's ring (N = 12, L = 264 m,
# cosine V, a = 0.8). `platoon experiments` sets vehicles.mix.fraction to 0, 0.1 ... 1. The position
# perturbation is small (0.01 m) so the growth rate is measured while the motion is still linear.
name: penetration_povm_in_ovm
description: 'P-OVM vehicles mixed into OVM traffic on the paper ring (the fraction is set per run)'
road: {type: ring, length: 264.0}
vehicles:
  count: 12
  length: 5.0
  mix: {model: {type: povm, a: 0.8}, fraction: 0.5, placement: even, seed: 1}
model: {type: ovm, a: 0.8}
optimal_velocity: {type: cosine, h_min: 7.0, h_max: 37.0, v_max: 20.0}
leader: {type: ring_follow}
initial:
  headway: 22.0
  perturbation: {position: [0.0, 0.01], velocity: [0.0, 0.0], seed: 1}
simulation: {dt: 0.1, duration: 60.0}
