# Fire truck (tiller truck): car-like tractor (steering phi0, wheelbase l0) and a trailer of
# length l1 whose rear wheels are steered by the tiller angle phi1
name: fire_truck
states: [x, y, phi0, theta0, phi1, theta1]
inputs: [v, w0, w1]
parameters: {l0: 0.2, l1: 0.4}
vector_fields:
  v:  [cos(theta0), sin(theta0), 0, tan(phi0)/l0, 0, sin(phi1 - theta1 + theta0)/(l1*cos(phi1))]
  w0: [0, 0, 1, 0, 0, 0]
  w1: [0, 0, 0, 0, 1, 0]
setpoint: [0, 0, 0, 0, 0, 0]
input_bounds: {v: [-0.5, 0.5], w0: [-1, 1], w1: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
