# A disk (coin) rolling upright without slipping on the plane: contact point (x, y), heading
# theta, rolling angle phi; inputs: rolling rate and turning rate (radius R)
name: rolling_disk
states: [x, y, theta, phi]
inputs: [roll, turn]
parameters: {R: 0.1}
vector_fields:
  roll: [R*cos(theta), R*sin(theta), 0, 1]
  turn: [0, 0, 1, 0]
setpoint: [0, 0, 0, 0]
input_bounds: {roll: [-5, 5], turn: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
