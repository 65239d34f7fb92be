# Monte Carlo over the channel: leader-link loss x delay, P-OVM (a = 0.8) on the paper's ring,
# 8 channel seeds per point (repeats). The plot averages the repeats.
# platoon sweep config/sweeps/loss_delay.yaml --out out/sweep_loss
# platoon sweep plot out/sweep_loss --metric headway_std_m
scenario: ../ring_povm.yaml
axes:
  network.leader.loss: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
  network.leader.delay: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
repeats: 8
