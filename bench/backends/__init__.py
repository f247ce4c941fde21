"""The scaled OCP and the riccati backend against the ipopt backend (README.md)."""
