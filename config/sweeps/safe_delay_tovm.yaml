# Safe-delay map, T-OVM on the paper's ring (N = 12, 60 s, b = 0.4): sensitivity a x leader-link delay.
# platoon sweep config/sweeps/safe_delay_tovm.yaml --out out/sweep_tovm
# platoon sweep plot out/sweep_tovm --metric min_headway_m
scenario: ../ring_povm.yaml
set: {model: {type: tovm, a: 0.6, b: 0.4}, name: ring_tovm}
axes:
  model.a: {linspace: [0.2, 2.4, 23]}
  network.leader.delay: {linspace: [0.0, 1.0, 11]}
