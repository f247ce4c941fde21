# A ball of radius R rolled between two plates: contact point (x, y) and the ball's attitude
# in ZYX Euler angles (yaw, pitch, roll); the inputs move the contact point.  The chart is
# singular at pitch = +-pi/2 (no state bounds: the derived domain keeps the plan off it)
name: ball_plate
states: [x, y, yaw, pitch, roll]
inputs: [vx, vy]
parameters: {R: 0.5}
vector_fields:
  vx: [1, 0, sin(pitch)*sin(yaw)/(R*cos(pitch)), cos(yaw)/R, sin(yaw)/(R*cos(pitch))]
  vy: [0, 1, -sin(pitch)*cos(yaw)/(R*cos(pitch)), sin(yaw)/R, -cos(yaw)/(R*cos(pitch))]
setpoint: [0, 0, 0, 0, 0]
input_bounds: {vx: [-1, 1], vy: [-1, 1]}
mpc: {sampling_time: 0.25, horizon: 60, substeps: 4}
