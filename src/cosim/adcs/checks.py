"""Value checks shared by the ADCS parameter sets."""

from __future__ import annotations

import math


def non_finite(params) -> list[str]:
    """What is not finite among a parameter set's fields, in words."""
    return [f"{k} = {v} is not finite" for k, v in vars(params).items()
            if not math.isfinite(v)]
