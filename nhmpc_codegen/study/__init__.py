"""Many closed loops: the Dask engine (engine), convergence studies and nhmpc-study (studies),
the weight tuner (tuning).  Imports ``run``, ``emit`` and ``derive``; never the command line."""
