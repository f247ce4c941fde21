name: two_trailers_dock
description: >-
  Differential drive with two trailers (paper eq:2trailer) that reverses its trailers into a
  dock between parked trailers (issue 34): the shipped two trailers with a run-time setpoint,
  the hitch rows of the yard (+-1.4 rad, margin 0.25) and obstacle rows with a route
states: [x, y, theta, theta1, theta2]
inputs: [v, omega]
parameters: {l1: 0.2, l2: 0.2}
vector_fields:
  v:     [cos(theta), sin(theta), 0, sin(theta - theta1)/l1, cos(theta - theta1)*sin(theta1 - theta2)/l2]
  omega: [0, 0, 1, 0, 0]
setpoint: runtime
# slower than the yard's (|v| <= 1): the intersample allowance (sag, dt^2/8 max|v''|) grows
# with v^2, 0.07 m at |v| <= 1 against a dock 0.07 m wider than the trailers on each side
input_bounds: {v: [-0.4, 0.4], omega: [-0.5, 0.5]}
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
path_constraints:
  hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4], margin: 0.25}
  hitch2: {expr: theta1 - theta2, bounds: [-1.4, 1.4], margin: 0.25}
obstacles: {max: 64, max_vertices: 16, nearest: 4, route_nodes: 400000, route_ahead: 2}
