# Hopping robot in the flight phase (Murray-Sastry): body angle psi, leg extension l, leg
# angle theta; angular momentum zero; body inertia I, leg mass m at distance d + l
name: hopping_robot
states: [psi, l, theta]
inputs: [turn, extend]
parameters: {I: 1, m: 2, d: 0.4}
vector_fields:
  turn:   [1, 0, -I/(I + m*(l + d)**2)]
  extend: [0, 1, 0]
setpoint: [0, 0.1, 0]
state_bounds: {l: [0, 0.25]}
input_bounds: {turn: [-1, 1], extend: [-0.5, 0.5]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
