"""The state estimate under measurement noise (README.md)."""
