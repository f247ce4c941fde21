"""Fewer interior-point iterations in the riccati backend's hard steps (README.md)."""
