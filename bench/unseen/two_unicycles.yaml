# Two unicycles treated as one system (e.g. two robots parked by one controller)
name: two_unicycles
states: [x1, y1, th1, x2, y2, th2]
inputs: [v1, w1, v2, w2]
vector_fields:
  v1: [cos(th1), sin(th1), 0, 0, 0, 0]
  w1: [0, 0, 1, 0, 0, 0]
  v2: [0, 0, 0, cos(th2), sin(th2), 0]
  w2: [0, 0, 0, 0, 0, 1]
setpoint: [0, 0, 0, 1, 0, 0]
input_bounds: {v1: [-1, 1], w1: [-1, 1], v2: [-1, 1], w2: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
