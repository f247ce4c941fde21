"""The region of attraction from a practical yard (README.md, acceptance.md)."""
