"""The long warm steps at manoeuvre switches and their remedies (README.md)."""
