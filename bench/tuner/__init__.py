"""The weight tuner: time per vehicle and its budget (README.md)."""
