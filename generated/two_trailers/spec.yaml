name: two_trailers
description: Differential drive with two trailers (paper eq:2trailer), forward parking
states: [x, y, theta, theta1, theta2]
inputs: [v, omega]
parameters: {l1: 0.2, l2: 0.2}
vector_fields:
  v:     [cos(theta), sin(theta), 0, sin(theta - theta1)/l1, cos(theta - theta1)*sin(theta1 - theta2)/l2]
  omega: [0, 0, 1, 0, 0]
setpoint: [0, 0, 0, 0, 0]
input_bounds: {v: [-1, 1], omega: [-1, 1]}
cost:
  type: tailored
  state_weights: [1.0e-8, 1.0e-3, 1, 1, 1]
  input_weights: [1.0e-10, 1.0e-10]
  degree: minimal
mpc: {sampling_time: 0.25, horizon: 80, substeps: 4}
solver: {max_iter: 500, tol: 1.0e-10, max_time: 0.25}
drawing:
  position: [x, y]
  heading: theta
  body: {length: 0.2, width: 0.12}
  trailers: [{heading: theta1, length: l1}, {heading: theta2, length: l2}]
footprint:                 # the drawn outlines, for clearance (host side)
  body: [[-0.04, -0.06], [0.16, -0.06], [0.16, 0.06], [-0.04, 0.06]]
  trailers:
    - [[-0.04, -0.06], [0.06, -0.06], [0.06, 0.06], [-0.04, 0.06]]
    - [[-0.04, -0.06], [0.06, -0.06], [0.06, 0.06], [-0.04, 0.06]]
  margin: 0.01
