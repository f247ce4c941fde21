# Kinematic underwater vehicle: position (x, y, z) and ZYX Euler angles (yaw psi, pitch
# theta, roll phi); inputs: surge speed u and the body rates p, q, r
name: underwater
states: [x, y, z, psi, theta, phi]
inputs: [u, p, q, r]
vector_fields:
  u: [cos(psi)*cos(theta), sin(psi)*cos(theta), -sin(theta), 0, 0, 0]
  p: [0, 0, 0, 0, 0, 1]
  q: [0, 0, 0, sin(phi)/cos(theta), cos(phi), sin(phi)*tan(theta)]
  r: [0, 0, 0, cos(phi)/cos(theta), -sin(phi), cos(phi)*tan(theta)]
setpoint: [0, 0, 0, 0, 0, 0]
input_bounds: {u: [-1, 1], p: [-1, 1], q: [-1, 1], r: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
