# Planar free-floating space robot: base angle theta0 and two joint angles; the joints are
# driven, the base turns by conservation of angular momentum (zero); parked with the elbow
# bent (theta2 = pi/2), where the coupling's derivative does not vanish
name: space_robot
states: [theta0, theta1, theta2]
inputs: [w1, w2]
parameters: {a: 3, b: 1, c: 0.5}
vector_fields:
  w1: [-(b + c*cos(theta2))/(a + 2*c*cos(theta2)), 1, 0]
  w2: [-(c + c*cos(theta2))/(a + 2*c*cos(theta2)), 0, 1]
setpoint: [0, 0, pi/2]
input_bounds: {w1: [-1, 1], w2: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
