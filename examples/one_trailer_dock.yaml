name: one_trailer_dock
description: >-
  Differential drive with one trailer (paper eq:1trailer) that reverses its trailer into a dock
  between parked trailers (issue 34): the shipped one trailer with a run-time setpoint, the
  hitch row of the yard (+-1.4 rad, margin 0.25) and obstacle rows with a route
states: [x, y, theta, theta1]
inputs: [v, omega]
parameters: {l1: 0.19}
vector_fields:
  v:     [cos(theta), sin(theta), 0, sin(theta - theta1)/l1]
  omega: [0, 0, 1, 0]
setpoint: runtime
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
path_constraints: {hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4], margin: 0.25}}
obstacles: {max: 64, max_vertices: 16, nearest: 4, route_nodes: 400000, route_ahead: 2}
