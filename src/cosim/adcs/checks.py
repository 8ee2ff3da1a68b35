"""Value checks shared by the ADCS parameter sets."""

from __future__ import annotations

import math
from typing import TypeVar

Params = TypeVar("Params")


def non_finite(params) -> list[str]:
    """What is not finite among a parameter set's fields, in words."""
    return [f"{k} = {v} is not finite" for k, v in vars(params).items()
            if not math.isfinite(v)]


def checked(params: Params) -> Params:
    """The parameter set, or ValueError naming everything wrong with it."""
    problems = params.problems()
    if problems:
        raise ValueError("; ".join(problems))
    return params
