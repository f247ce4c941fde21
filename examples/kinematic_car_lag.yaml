name: kinematic_car_lag
description: The kinematic car (l = 0.2) on a drive whose velocities follow the commands with a first-order lag (issue 36), parallel parking
states: [x, y, theta, phi]
inputs: [v, omega]
parameters: {l: 0.2}
vector_fields:
  v:     [cos(theta)*cos(phi), sin(theta)*cos(phi), sin(phi)/l, 0]
  omega: [0, 0, 0, 1]
setpoint: [0, 0, 0, 0]
input_bounds: {v: [-1, 1], omega: [-1, 1]}
# the controller's state is (x, y, theta, phi, w_v, w_omega), its inputs the commands
actuators: {v: {lag: 0.1}, omega: {lag: 0.05}}
cost:
  type: tailored
  # q on z(x), then on the velocities w_v, w_omega (as small as the inputs' r)
  state_weights: [1.0e-6, 1, 1, 1, 1.0e-9, 1.0e-9]
  input_weights: [1.0e-9, 1.0e-9]
  degree: minimal
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
solver: {max_iter: 500, tol: 1.0e-10, max_time: 0.25}
drawing:
  position: [x, y]
  heading: theta
  body: {length: 0.3, width: 0.15}
  steering: {angle: phi, wheelbase: l}
