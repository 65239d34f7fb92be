# The paper's ring (N = 12, L = 264 m, cosine V) driven by FVDM instead of OVM.
# V'(22) = pi/3 = 1.047: kappa + 2 lambda = 1.41 < 2.09, so the uniform flow is linearly
# unstable and the perturbation grows into a jam, more slowly than under OVM with a = 0.41.
name: ring_fvdm
road: {type: ring, length: 264.0}
vehicles: {count: 12, length: 5.0}
model: {type: fvdm, kappa: 0.41, lambda: 0.5}
initial: {perturbation: {position: [0.0, 1.0], velocity: [0.0, 0.5], seed: 3}}
simulation: {dt: 0.1, duration: 60.0}
