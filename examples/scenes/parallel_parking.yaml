# The seed car (examples/kinematic_car_runtime.yaml, wheelbase 0.2, footprint 0.335 x 0.14)
# parallel parks into a slot 1.5x its length (0.5) between two parked cars of its own size on
# the kerb line, the kerb 0.03 below its side. It starts in the lane beside the front car.
# nhmpc-sim OUTDIR --scene examples/scenes/parallel_parking.yaml --plot scene.png
description: parallel parking between two parked cars, kerb below (issue 34)
start: [0.5, 0.22, 0, 0]
goal: [0, 0, 0, 0]
obstacles:
  - [[-0.48, -0.07], [-0.15, -0.07], [-0.15, 0.07], [-0.48, 0.07]]    # the car behind the slot
  - [[0.355, -0.07], [0.685, -0.07], [0.685, 0.07], [0.355, 0.07]]    # the car in front
  - [[-0.9, -0.2], [1.1, -0.2], [1.1, -0.1], [-0.9, -0.1]]            # the kerb
duration: 30
