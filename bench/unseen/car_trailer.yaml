# Car-like tractor (reference on the rear axle, steering angle phi, wheelbase l) towing an
# on-axle trailer of length d
name: car_trailer
states: [x, y, theta, phi, theta1]
inputs: [v, omega]
parameters: {l: 0.2, d: 0.3}
vector_fields:
  v:     [cos(theta), sin(theta), tan(phi)/l, 0, sin(theta - theta1)/d]
  omega: [0, 0, 0, 1, 0]
setpoint: [0, 0, 0, 0, 0]
input_bounds: {v: [-0.5, 0.5], omega: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 80, substeps: 4}
