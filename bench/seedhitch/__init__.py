"""The paper's seed scenarios with hitch rows (README.md)."""
