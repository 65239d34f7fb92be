name: ring_ovm
road: {type: ring, length: 264.0}
vehicles: {count: 12, length: 5.0}
model: {type: ovm, a: 0.8}
optimal_velocity: {type: cosine, h_min: 7.0, h_max: 37.0, v_max: 20.0}
leader: {type: ring_follow}
initial: {headway: 22.0, perturbation: {position: [0.0, 5.0], velocity: [0.0, 5.0], seed: 1}}
simulation: {dt: 0.1, duration: 60.0}
network: {leader: {delay: 0.0, jitter: 0.0, loss: 0.0}, predecessor: {delay: 0.0, jitter: 0.0, loss: 0.0}}
