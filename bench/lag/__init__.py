"""The shipped kinematic controllers on a plant whose velocities lag (README.md)."""
