"""`make bench`'s sections 1-4: the compiled controller against CasADi-Python, pipeline, memory, profile (README.md)."""
