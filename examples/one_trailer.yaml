name: one_trailer
description: Differential drive with one trailer (paper eq:1trailer), parallel parking
states: [x, y, theta, theta1]
inputs: [v, omega]
parameters: {l1: 0.19}
vector_fields:
  v:     [cos(theta), sin(theta), 0, sin(theta - theta1)/l1]
  omega: [0, 0, 1, 0]
setpoint: [0, 0, 0, 0]
input_bounds: {v: [-0.4, 0.4], omega: [-pi/8, pi/8]}
cost:
  type: tailored
  state_weights: [1.0e-6, 1, 1, 1]
  input_weights: [1.0e-8, 1.0e-8]
  degree: minimal
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
solver: {max_iter: 500, tol: 1.0e-10, max_time: 0.25}
drawing:
  position: [x, y]
  heading: theta
  body: {length: 0.2, width: 0.15}
  trailers: [{heading: theta1, length: l1}]
footprint:                 # the drawn outlines, for clearance (host side)
  body: [[-0.04, -0.075], [0.16, -0.075], [0.16, 0.075], [-0.04, 0.075]]
  trailers: [[[-0.04, -0.075], [0.06, -0.075], [0.06, 0.075], [-0.04, 0.075]]]
  margin: 0.01
