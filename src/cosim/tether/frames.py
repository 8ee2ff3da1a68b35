"""The orbital (LVLH) frame seen from B, and B's attitude and rate relative to it.

LVLH here is the frame B is nominally aligned with (TETHER.md's initial state):
l1 = local zenith r/|r|, l2 = h x l1 (along the velocity for a circular orbit),
l3 = h/|h| (orbit normal), h = r x v. Attitude angles are a 3-2-1 sequence from LVLH to B:
pitch about the orbit normal (axis 3), then roll about the new velocity axis (2), then yaw
about the new zenith axis (1). Rates are the body-axis components of B's angular velocity
relative to LVLH: rate_roll on b2, rate_pitch on b3, rate_yaw on b1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.vector import cross, norm


@dataclass
class Attitude:
    roll: float
    pitch: float
    yaw: float
    rate_roll: float
    rate_pitch: float
    rate_yaw: float


def lvlh_axes(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rows: the LVLH axes (zenith, along-track, normal) resolved in the frame of r and v."""
    zenith = r / norm(r)
    h = cross(r, v)
    normal = h / norm(h)
    return np.array([zenith, cross(normal, zenith), normal])


def lvlh_rate(r: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Inertial angular velocity of LVLH, in the frame of r, v and a (inertial acceleration).

    About the normal at |h|/r^2; about the zenith at r (a . normal)/|h| when forces other
    than central gravity tilt the orbit plane; none about the along-track axis.
    """
    h = cross(r, v)
    h_norm = norm(h)
    r_norm = norm(r)
    normal = h / h_norm
    return normal * h_norm / r_norm**2 + (r / r_norm) * r_norm * (a @ normal) / h_norm


def attitude(axes: np.ndarray, relative_rate_body: np.ndarray) -> Attitude:
    """3-2-1 angles from the DCM C (v_b = C v_lvlh); `axes` rows are LVLH axes in b."""
    c = axes.T
    pitch = math.atan2(c[0, 1], c[0, 0])
    roll = -math.asin(max(-1.0, min(1.0, c[0, 2])))
    yaw = math.atan2(c[1, 2], c[2, 2])
    w = relative_rate_body
    return Attitude(roll, pitch, yaw, float(w[1]), float(w[2]), float(w[0]))
