"""The derivation (paper Secs. 3-4), bottom layer: vehicle YAML -> VehicleSpec -> Lie algebra ->
privileged coordinates -> nilpotent approximation -> tailored cost, witnesses, domain and the
dilation chart, chained by :func:`design.derive`.  SymPy only; imports nothing above it."""
