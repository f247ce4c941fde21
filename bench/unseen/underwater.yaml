# Kinematic underwater vehicle (the paper's "further applications", issue 24): position
# (x, y, z), ZYX Euler angles roll phi, pitch theta, yaw psi; inputs: surge speed u and the
# body rates p, q, r (no sway or heave: the non-holonomic constraints).  nx 6, nu 4, growth
# (4, 6); singular at cos(theta) = 0.  Weights omitted: nhmpc-gen tunes them.
name: underwater
states: [x, y, z, phi, theta, psi]
inputs: [u, p, q, r]
vector_fields:
  u: [cos(psi)*cos(theta), sin(psi)*cos(theta), -sin(theta), 0, 0, 0]
  p: [0, 0, 0, 1, 0, 0]
  q: [0, 0, 0, sin(phi)*tan(theta), cos(phi), sin(phi)/cos(theta)]
  r: [0, 0, 0, cos(phi)*tan(theta), -sin(phi), cos(phi)/cos(theta)]
setpoint: [0, 0, 0, 0, 0, 0]
input_bounds: {u: [-1, 1], p: [-1, 1], q: [-1, 1], r: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 40, substeps: 4}
solver: {backend: riccati}
