"""Eight vehicles no example or test covers (README.md; their specs are the *.yaml files here)."""
