name: kinematic_car_rt
description: Kinematic car whose setpoint is set at run time (z = z(x; d), paper Sec. 5.2 at any d)
states: [x, y, theta, phi]
inputs: [v, omega]
parameters: {l: 0.2}
vector_fields:
  v:     [cos(theta)*cos(phi), sin(theta)*cos(phi), sin(phi)/l, 0]
  omega: [0, 0, 0, 1]
setpoint: runtime
input_bounds: {v: [-1, 1], omega: [-1, 1]}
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
footprint:                 # the outline for clearance (host side): a 4.7 m x 1.9 m passenger
  # car with a 2.8 m wheelbase scaled to l = 0.2 (1/14), about the rear axle P
  body: [[-0.065, -0.07], [0.27, -0.07], [0.27, 0.07], [-0.065, 0.07]]
  margin: 0.01
