"""Equations of motion of spacecraft B and the lumped-mass tether, in numpy.

This is the readable statement of the model (TETHER.md); `kernel.c` computes the same
numbers faster, and a test holds the two together.

Everything is resolved in the body frame b of B (the note's choice: relative positions
keep their digits next to a 7000 km orbit radius). The state vector is

    y = [w(3), vC(3), rC(3), quat(4), v1(3), q1(3), v2(3), q2(3), ..., vn(3), qn(3)]

- w: inertial angular velocity of B; vC: inertial velocity of C; rC: E to C;
- quat: attitude of B in the inertial frame N (scalar first, v_N = R(quat) v_b), carried
  for diagnostics (momentum in N), it does not feed back;
- vj: inertial velocity of particle Pj, qj: exit point P0 to Pj. P1 is nearest the exit,
  Pn is the payload.

Newton-Euler in b (equivalent to the note's Kane equations 8-15):

    I w'            = -w x I w + M_ext + tau (p x q1)
    mB (vC' + w x vC) = mB g(C) + tau q1
    mj (vj' + w x vj) = mj g(Pj) + springs on Pj - [j = 1] tau q1
    qj'             = vj - vC - w x (p + qj)
    rC'             = vC - w x rC

The deploying segment P0-P1 is the constraint e = |q1|^2 - y4^2 = 0, y4 = l - (n-1) Ls,
enforced as e'' + kv e' + kp e = 0 (Baumgarte). With s = q1' this is one linear equation

    q1.v1' - q1.vC' - y.w' = G,   y = p x q1,
    G = q1.(w x s) - |s|^2 + l'^2 + y4 l'' - (kv e' + kp e) / 2

(the printed Eqs. 17, 19, 22b slip a sign and a factor 2). Because the mass matrix is
diagonal, tau comes out in closed form, one division:

    tau = [q1.(a1 - aC) - y.(I^-1 A_w) - G] / D,   D = |q1|^2 (1/m1 + 1/mB) + y.(I^-1 y)

with a1, aC, A_w the accelerations and moment without the constraint force. Cost O(n).
The exit tension is T = tau |q1| (positive pulls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.constants import MU_EARTH
from cosim.vector import cross

BODY_STATES = 13  # w, vC, rC, quat
PARTICLE_STATES = 6  # v, q


@dataclass
class Constants:
    """What the equations need, flat (the same list the kernel takes)."""

    spacecraft_mass: float
    inertia: np.ndarray  # (3,)
    exit_offset: np.ndarray  # (3,)
    spring_stiffness: float
    spring_damping: float
    segment_length: float
    kv: float
    kp: float
    mu: float = MU_EARTH


@dataclass
class LengthNow:
    """l, l', l'' at the evaluation time."""

    length: float
    rate: float
    acceleration: float


def split(y: np.ndarray, n: int):
    w, vC, rC, quat = y[0:3], y[3:6], y[6:9], y[9:13]
    particles = y[BODY_STATES:BODY_STATES + PARTICLE_STATES * n].reshape(n, PARTICLE_STATES)
    return w, vC, rC, quat, particles[:, 0:3], particles[:, 3:6]


def gravity(r: np.ndarray, mu: float) -> np.ndarray:
    """Point-mass gravity at positions r (..., 3)."""
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    return -mu * r / dist**3


def relative_velocities(w, vC, V, Q, p) -> np.ndarray:
    """qj' = vj - vC - w x (p + qj), for all particles at once."""
    return V - vC - np.cross(w, p + Q)


def spring_forces(Q: np.ndarray, Qdot: np.ndarray, c: Constants):
    """Forces on each particle from the segment springs, and each spring's stretch.

    Spring j joins P(j-1) and Pj (j = 2..n). It cannot push.
    """
    n = len(Q)
    forces = np.zeros_like(Q)
    if n < 2:
        return forces, np.zeros(0)
    d = Q[1:] - Q[:-1]
    dist = np.linalg.norm(d, axis=1)
    unit = d / dist[:, None]
    stretch = dist - c.segment_length
    stretch_rate = np.einsum("ij,ij->i", unit, Qdot[1:] - Qdot[:-1])
    pull = np.where(stretch > 0.0, c.spring_stiffness * stretch + c.spring_damping * stretch_rate,
                    0.0)
    pull = np.maximum(pull, 0.0)  # damping may not make a taut string push either
    f = pull[:, None] * unit  # pulls Pj back toward P(j-1)
    forces[1:] -= f
    forces[:-1] += f
    return forces, stretch


def derivatives(y: np.ndarray, n: int, masses: np.ndarray, c: Constants, ell: LengthNow,
                torque: np.ndarray) -> tuple[np.ndarray, float]:
    """dy/dt and tau (tension / |q1|), by the closed-form elimination."""
    w, vC, rC, _quat, V, Q = split(y, n)
    p, inertia, mB = c.exit_offset, c.inertia, c.spacecraft_mass
    Qdot = relative_velocities(w, vC, V, Q, p)
    springs, _ = spring_forces(Q, Qdot, c)
    # Accelerations (derivatives of body-frame components) without the constraint force
    a_C = gravity(rC, c.mu) - cross(w, vC)
    a_P = gravity(rC + p + Q, c.mu) + springs / masses[:, None] - np.cross(w, V)
    wdot_free = (-cross(w, inertia * w) + torque) / inertia
    # The constraint: one scalar equation for tau
    q1, s = Q[0], Qdot[0]
    y_lever = cross(p, q1)
    y4 = ell.length - (n - 1) * c.segment_length
    e = q1 @ q1 - y4 * y4
    edot = 2.0 * (q1 @ s) - 2.0 * y4 * ell.rate
    G = (q1 @ cross(w, s) - s @ s + ell.rate**2 + y4 * ell.acceleration
         - 0.5 * (c.kv * edot + c.kp * e))
    D = (q1 @ q1) * (1.0 / masses[0] + 1.0 / mB) + y_lever @ (y_lever / inertia)
    tau = (q1 @ (a_P[0] - a_C) - y_lever @ wdot_free - G) / D
    a_C = a_C + tau * q1 / mB
    a_P[0] -= tau * q1 / masses[0]
    wdot = wdot_free + tau * y_lever / inertia
    return assemble(y, n, wdot, a_C, a_P, Qdot), tau


def assemble(y, n, wdot, vCdot, Vdot, Qdot) -> np.ndarray:
    w, vC, rC, quat, _, _ = split(y, n)
    out = np.empty_like(y)
    out[0:3] = wdot
    out[3:6] = vCdot
    out[6:9] = vC - cross(w, rC)
    out[9:13] = quaternion_rate(quat, w)
    particles = out[BODY_STATES:].reshape(n, PARTICLE_STATES)
    particles[:, 0:3] = Vdot
    particles[:, 3:6] = Qdot
    return out


def derivatives_dense(y: np.ndarray, n: int, masses: np.ndarray, c: Constants, ell: LengthNow,
                      torque: np.ndarray) -> tuple[np.ndarray, float]:
    """The same equations, solved the obvious way: one (7 + 3n)-square linear system.

    [ M  -h ] [U'  ]   [ F ]     M = diag(I, mB, mB, mB, m1, m1, m1, ...),
    [ h^T 0 ] [tau ] = [-G ]     h = [p x q1, q1, -q1, 0, ...] (the constraint's direction).
    Used to measure what the closed form saves (benchmarks/), and as a cross-check.
    """
    w, vC, rC, _quat, V, Q = split(y, n)
    p, inertia, mB = c.exit_offset, c.inertia, c.spacecraft_mass
    Qdot = relative_velocities(w, vC, V, Q, p)
    springs, _ = spring_forces(Q, Qdot, c)
    size = 6 + 3 * n
    mass_diag = np.concatenate([inertia, np.full(3, mB), np.repeat(masses, 3)])
    force = np.concatenate([
        -cross(w, inertia * w) + torque,
        mB * (gravity(rC, c.mu) - cross(w, vC)),
        (masses[:, None] * (gravity(rC + p + Q, c.mu) - np.cross(w, V)) + springs).ravel(),
    ])
    q1, s = Q[0], Qdot[0]
    h = np.zeros(size)
    h[0:3] = cross(p, q1)
    h[3:6] = q1
    h[6:9] = -q1
    y4 = ell.length - (n - 1) * c.segment_length
    e = q1 @ q1 - y4 * y4
    edot = 2.0 * (q1 @ s) - 2.0 * y4 * ell.rate
    G = (q1 @ cross(w, s) - s @ s + ell.rate**2 + y4 * ell.acceleration
         - 0.5 * (c.kv * edot + c.kp * e))
    system = np.zeros((size + 1, size + 1))
    system[:size, :size] = np.diag(mass_diag)
    system[:size, size] = -h
    system[size, :size] = h
    rhs = np.concatenate([force, [-G]])
    solution = np.linalg.solve(system, rhs)
    accel, tau = solution[:size], solution[size]
    return assemble(y, n, accel[0:3], accel[3:6], accel[6:].reshape(n, 3), Qdot), tau


def quaternion_rate(quat: np.ndarray, w: np.ndarray) -> np.ndarray:
    """d(quat)/dt = quat (x) (0, w) / 2, scalar first, w in body axes."""
    q0, q1, q2, q3 = quat
    return 0.5 * np.array([
        -q1 * w[0] - q2 * w[1] - q3 * w[2],
        q0 * w[0] + q2 * w[2] - q3 * w[1],
        q0 * w[1] + q3 * w[0] - q1 * w[2],
        q0 * w[2] + q1 * w[1] - q2 * w[0],
    ])


def rotation_matrix(quat: np.ndarray) -> np.ndarray:
    """R with v_N = R v_b."""
    q0, q1, q2, q3 = quat / np.linalg.norm(quat)
    return np.array([
        [1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)],
    ])


def linear_momentum(y, n, masses, c: Constants) -> np.ndarray:
    """Total linear momentum, in N."""
    _, vC, _, quat, V, _ = split(y, n)
    return rotation_matrix(quat) @ (c.spacecraft_mass * vC + masses @ V)


def angular_momentum(y, n, masses, c: Constants) -> np.ndarray:
    """Total angular momentum about E, in N."""
    w, vC, rC, quat, V, Q = split(y, n)
    r = rC + c.exit_offset + Q
    h_b = c.inertia * w + c.spacecraft_mass * cross(rC, vC) + (masses[:, None]
                                                               * np.cross(r, V)).sum(axis=0)
    return rotation_matrix(quat) @ h_b


def energy(y, n, masses, c: Constants) -> float:
    """Kinetic + gravitational + spring energy (J)."""
    w, vC, rC, _quat, V, Q = split(y, n)
    r = rC + c.exit_offset + Q
    kinetic = 0.5 * (w @ (c.inertia * w) + c.spacecraft_mass * (vC @ vC)
                     + masses @ np.einsum("ij,ij->i", V, V))
    potential = -c.mu * (c.spacecraft_mass / np.linalg.norm(rC)
                         + masses @ (1.0 / np.linalg.norm(r, axis=1)))
    _, stretch = spring_forces(Q, np.zeros_like(Q), c)
    elastic = 0.5 * c.spring_stiffness * np.sum(np.maximum(stretch, 0.0) ** 2)
    return float(kinetic + potential + elastic)
