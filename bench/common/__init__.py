"""Helpers shared by the bench topics: `make` in an OUTDIR (make.py), the scaled NLP in CasADi-Python (scaled_nlp.py)."""
