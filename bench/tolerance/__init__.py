"""Parking tolerance under measurement noise (README.md)."""
