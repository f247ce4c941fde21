# The two trailers (examples/two_trailers_dock.yaml, hitches 0.2, tractor 0.2 x 0.12, trailers
# 0.1 x 0.12) reverse both trailers into a dock between two parked trailers, a wall behind:
# the dock is 0.26 wide for the 0.12 wide trailers.  The tractor starts in line with the dock.
# nhmpc-sim OUTDIR --scene examples/scenes/two_trailer_dock.yaml --duration 60 --plot dock.png
description: a tractor reverses two trailers into a dock between parked trailers (issue 34)
start: [1.0, 0, 0, 0, 0]
goal: [0, 0, 0, 0, 0]
obstacles:
  - [[-0.7, 0.13], [0.1, 0.13], [0.1, 0.28], [-0.7, 0.28]]      # the parked trailer left
  - [[-0.7, -0.28], [0.1, -0.28], [0.1, -0.13], [-0.7, -0.13]]  # the parked trailer right
  - [[-0.85, -0.3], [-0.52, -0.3], [-0.52, 0.3], [-0.85, 0.3]]  # the wall behind the dock
duration: 60
