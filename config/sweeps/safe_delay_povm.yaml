# Safe-delay map, P-OVM on the paper's ring (N = 12, 60 s): sensitivity a x leader-link delay.
# platoon sweep config/sweeps/safe_delay_povm.yaml --out out/sweep_povm
# platoon sweep plot out/sweep_povm --metric min_headway_m   (white: simulated boundary, red: linear)
scenario: ../ring_povm.yaml
axes:
  model.a: {linspace: [0.2, 2.4, 23]}
  network.leader.delay: {linspace: [0.0, 1.0, 11]}
