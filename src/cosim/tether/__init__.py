"""Tether and spacecraft dynamics: the lumped-mass deployment model of the note.

- `parameters`: the model's inputs with their defaults and checks.
- `deployment`: the length law l(t) in closed form, piece by piece.
- `dynamics`: the equations of motion, readable, in numpy (the reference).
- `kernel`: the same equations compiled from `kernel.c`, for speed.
- `model`: the simulator: state, events (phase changes, particle insertions), outputs.
"""

from cosim.tether.model import TetherModel
from cosim.tether.parameters import Mode, TetherParameters

__all__ = ["Mode", "TetherModel", "TetherParameters"]
