"""The kinematic car's convergence study on the Dask engine (README.md)."""
