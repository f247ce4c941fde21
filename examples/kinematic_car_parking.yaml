name: kinematic_car_park
description: >-
  Kinematic car that parks among run-time obstacles (issue 34): the seed car's model and
  weights with a passenger car's footprint and limits (TPCAP's, scaled by 1/14 onto l = 0.2:
  2.5 m/s, steering 0.75 rad at 0.5 rad/s), a run-time setpoint, obstacle rows
states: [x, y, theta, phi]
inputs: [v, omega]
parameters: {l: 0.2}
vector_fields:
  v:     [cos(theta)*cos(phi), sin(theta)*cos(phi), sin(phi)/l, 0]
  omega: [0, 0, 0, 1]
setpoint: runtime
input_bounds: {v: [-0.18, 0.18], omega: [-0.5, 0.5]}
state_bounds: {phi: [-0.75, 0.75]}
cost:
  type: tailored
  state_weights: [1.0e-6, 1, 1, 1]
  input_weights: [1.0e-9, 1.0e-9]
  degree: minimal
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
solver: {max_iter: 500, tol: 1.0e-10, max_time: 0.25}
drawing:
  position: [x, y]
  heading: theta
  body: {length: 0.3, width: 0.15}
  steering: {angle: phi, wheelbase: l}
footprint:                 # a 4.7 m x 1.9 m passenger car with a 2.8 m wheelbase scaled to
  # l = 0.2 (1/14), about the rear axle P
  body: [[-0.065, -0.07], [0.27, -0.07], [0.27, 0.07], [-0.065, 0.07]]
  margin: 0.01
obstacles: {max: 64, max_vertices: 16, nearest: 4, route_nodes: 200000, route_ahead: 2}
