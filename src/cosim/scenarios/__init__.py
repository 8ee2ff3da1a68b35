"""Assembled systems of the project's FMUs (wiring and parameters; the master runs them)."""
