name: unicycle
description: Differentially driven mobile robot (paper eq:unicycle), forward parking to d = (0.5, 0.3, pi/4)
states: [x, y, theta]
inputs: [v, omega]
vector_fields:
  v:     [cos(theta), sin(theta), 0]
  omega: [0, 0, 1]
setpoint: [0.5, 0.3, pi/4]
input_bounds: {v: [-1, 1], omega: [-1, 1]}
cost:
  type: tailored
  state_weights: [1, 1, 1]
  input_weights: [1.0e-2, 1.0e-2]
  degree: minimal
mpc: {sampling_time: 0.25, horizon: 40, substeps: 4}
solver: {max_iter: 500, tol: 1.0e-10, max_time: 0.25}
drawing: {position: [x, y], heading: theta, body: {length: 0.2, width: 0.15}}
footprint: {body: [[-0.04, -0.075], [0.16, -0.075], [0.16, 0.075], [-0.04, 0.075]], margin: 0.01}   # the drawn outline (host side)
