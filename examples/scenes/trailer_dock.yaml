# The one trailer (examples/one_trailer_dock.yaml, hitch 0.19, tractor 0.2 x 0.15, trailer
# 0.1 x 0.15) reverses its trailer into a dock between two parked trailers, a wall behind:
# the dock is 0.28 wide for the 0.15 wide trailer.  It starts in the yard beside the dock.
# nhmpc-sim OUTDIR --scene examples/scenes/trailer_dock.yaml --duration 60 --plot dock.png
description: a tractor reverses its trailer into a dock between parked trailers (issue 34)
start: [1.0, 0.45, 0, 0]
goal: [0, 0, 0, 0]
obstacles:
  - [[-0.45, 0.14], [0.1, 0.14], [0.1, 0.29], [-0.45, 0.29]]      # the parked trailer left
  - [[-0.45, -0.29], [0.1, -0.29], [0.1, -0.14], [-0.45, -0.14]]  # the parked trailer right
  - [[-0.6, -0.3], [-0.32, -0.3], [-0.32, 0.3], [-0.6, 0.3]]      # the wall behind the dock
duration: 60
