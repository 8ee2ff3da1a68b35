"""The tether/spacecraft simulator: state, the length law's events, insertions, outputs.

`TetherModel` advances the equations of `dynamics.py` (computed by `kernel.c`) with fixed
RK4 sub-steps (the default and the reference), an error-controlled embedded pair
(`integrator` "dopri5" or "dop853", tolerances `rtol`, `atol`) or, for a damped chain,
"ros34pw2": RK4 at omega_max h = 2 while particles are still to be inserted, the W-method
ROS34PW2 (springs implicit, error-controlled) once all are out. It stops exactly at every
instant where the motion is not smooth: the length law's joins (l = l1, l = l2, L) and
particle insertions (l = n Ls + delta). Because l(t) is known in closed form, those instants
are computed, not searched for; the adaptive step restarts small after each.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from cosim.tether import deployment, dynamics, frames, kernel
from cosim.tether.parameters import Integrator, Mode, TetherParameters
from cosim.vector import cross, norm

# RK4 sub-steps one advance may take: about a minute of computing (the note's whole 6 h run
# is 2.2 million). Past it the call is refused at once rather than hanging its host.
MAX_SUBSTEPS_PER_ADVANCE = 100_000_000
MAX_ADAPTIVE_STEPS = 20_000_000  # the same minute for Dormand-Prince (7 stages a step)
# "ros34pw2" steps RK4 at this omega_max h while insertions are ahead: each insertion's transient
# (the new particle's 0.1 m segment at the top of the spectrum, then the chain ringing) is
# where ROS34PW2 lost to RK4 (docs/tether-model.md, ROS34PW2: the hybrid); 2 is stable
# (below 2 sqrt 2) and, with the artefact modes damped, accurate (same doc)
ROS34_RK4_OMEGA_H = 2.0


@dataclass
class Outputs:
    """What users look at, SI, angles in rad."""

    time: float
    tension: float  # N, exit tension tau |q1|; negative: the tether would have to push
    length: float
    length_rate: float
    n_particles: int
    in_plane_angle: float  # C -> payload from the local nadir, positive leading
    out_of_plane_angle: float  # positive towards the orbit normal
    slack: bool
    slack_segments: int  # segment springs unloaded now (stretch <= 0)
    constraint_error: float  # e = |q1|^2 - y4^2, m^2
    omega: np.ndarray  # inertial rate of B, body axes
    attitude: frames.Attitude
    payload_lvlh: np.ndarray  # payload relative to C in LVLH (zenith, along, normal), m
    spring_tensions: np.ndarray | None  # N per segment spring (reference path only)


class SimulationError(RuntimeError):
    """The motion left the model's range (non-finite state, tether retrieved past P1)."""


class TetherModel:
    def __init__(self, params: TetherParameters | None = None, *, initial_stretch: float = 0.0,
                 use_kernel: bool = True, dense: bool = False):
        """`initial_stretch` (m per spring) perturbs the laid-out chain, for tests."""
        self.params = p = params or TetherParameters()
        p.check()
        self.constants = dynamics.Constants(
            spacecraft_mass=p.spacecraft_mass, inertia=np.array(p.inertia, float),
            exit_offset=np.array(p.exit_offset, float), spring_stiffness=p.spring_stiffness,
            spring_damping=p.segment_damping, segment_length=p.segment_length, kv=p.kv,
            kp=p.kp)
        self.torque = np.zeros(3)
        self.length_rate_command = 0.0
        self.dense = dense
        self._lib = kernel.load() if use_kernel else None
        self._set_up_integrator()
        self.time = 0.0
        self._lay_out(initial_stretch)
        c = self.constants
        self._kernel_constants = np.array([
            c.mu, c.spacecraft_mass, *c.inertia, *c.exit_offset, c.spring_stiffness,
            c.spring_damping, c.segment_length, c.kv, c.kp, 0.0, 0.0, 0.0])
        self._piece_array = np.zeros(5)
        self._observed = np.zeros(14)
        self._observed_p = kernel.pointer(self._observed)
        self._pointer_owners: tuple = ()
        self._outputs: Outputs | None = None
        self._event_cache: tuple | None = None  # (piece, n, next event): next_event_time

    # ---- set-up -------------------------------------------------------------------------
    def _set_up_integrator(self) -> None:
        p = self.params
        self.integrator = Integrator.of(p.integrator)
        if self.integrator != Integrator.RK4 and self._lib is None:
            raise ValueError(f"integrator {self.integrator.name.lower()} runs in the compiled "
                             "kernel only; the numpy reference steps rk4")
        # rtol, atol, hmax, steps one advance may take (accepted and rejected)
        self._tolerances = np.array([p.rtol, p.atol, p.max_step, MAX_ADAPTIVE_STEPS])
        # the adaptive step to try next (0: choose, after events), and the step controller's
        # memory: the last accepted step's error and length (kernel.c, tether_adaptive)
        self._step = np.zeros(3)
        # steps accepted, rejected, evaluations (summed over the run, RK4's too), the time
        # the adaptive integrator last reached, and ROS34PW2's factorisations (the kernel's
        # counts; step_counts is the first four, `factorisations` the fifth)
        self._counts = np.zeros(5)
        self.step_counts = self._counts[:4]
        self._adaptive_pointers = tuple(kernel.pointer(a) for a in (
            self._step, self._tolerances, self._counts))

    @property
    def factorisations(self) -> int:
        """ROS34PW2's factorisations of W over the run (0 for the other integrators)."""
        return int(self._counts[4])

    def insertions_ahead(self) -> bool:
        """Can a particle still be inserted (n < n_segments, and not stationkeeping)? While
        it can, "ros34pw2" steps RK4 at omega_max h = ROS34_RK4_OMEGA_H."""
        return self.n < self.params.n_segments and self.params.mode != Mode.STATIONKEEPING

    def substep(self, omega_h: float | None = None) -> float:
        """RK4 step for the dynamics present now: omega h <= rk4_omega_h (default 0.1; or
        `omega_h`) for the fastest of the constraint's Baumgarte poles and, once springs are
        out, the chain's highest mode (below 2 sqrt(ks/ms) for masses ms and springs ks)."""
        p = self.params
        omega_h = p.rk4_omega_h if omega_h is None else omega_h
        omega_fast = max(p.kv, math.sqrt(p.kp))
        if self.n > 1:
            omega_fast = max(omega_fast, 2.0 * math.sqrt(p.spring_stiffness / p.segment_mass))
        return min(p.max_substep, omega_h / omega_fast)

    def _lay_out(self, initial_stretch: float) -> None:
        """Circular orbit of C, B aligned with LVLH and turning with it, tether straight,
        tilted by the initial in-plane and out-of-plane angles, and turning about P0 at the
        initial rates relative to LVLH (B's axes are LVLH's at t = 0)."""
        p = self.params
        radius, omega = p.orbit_radius, p.orbit_rate
        length0 = p.stationkeeping_length if p.mode == Mode.STATIONKEEPING else p.initial_length
        if p.mode == Mode.RATE_LAW:
            self.pieces = deployment.rate_law(0.0, length0, p.alpha, omega, p.l1, p.l2,
                                              p.tether_length)
        else:
            self.pieces = deployment.constant_length(0.0, length0)
        rate0 = deployment.piece_at(self.pieces, 0.0).rate(0.0)
        ls, delta = p.segment_length, p.insertion_offset
        n = min(p.n_segments, 1 + max(0, math.floor((length0 - delta) / ls)))
        self.masses = np.full(n, p.segment_mass)
        self.masses[-1] = p.payload_mass + 0.5 * p.segment_mass
        theta, phi = p.initial_in_plane_angle, p.initial_out_of_plane_angle
        # the unit vector P0 -> payload in (zenith, along-track, normal), and its
        # derivatives in theta and phi
        direction = np.array([-math.cos(theta) * math.cos(phi),
                              math.sin(theta) * math.cos(phi), math.sin(phi)])
        d_theta = np.array([math.sin(theta), math.cos(theta), 0.0]) * math.cos(phi)
        d_phi = np.array([math.cos(theta) * math.sin(phi), -math.sin(theta) * math.sin(phi),
                          math.cos(phi)])
        swing = p.initial_in_plane_rate * d_theta + p.initial_out_of_plane_rate * d_phi
        y4 = length0 - (n - 1) * ls
        distances = y4 + np.arange(n) * (ls + initial_stretch)
        w = np.array([0.0, 0.0, omega])
        rC = np.array([radius, 0.0, 0.0])
        vC = np.array([0.0, radius * omega, 0.0])
        Q = distances[:, None] * direction
        V = vC + np.cross(w, self.constants.exit_offset + Q) + rate0 * direction
        if swing.any():  # (not otherwise: adding zeros could flip the sign of a zero)
            V = V + distances[:, None] * swing
        self.y = np.concatenate([w, vC, rC, [1.0, 0.0, 0.0, 0.0],
                                 np.hstack([V, Q]).ravel()])
        self.n = n

    # ---- inputs -------------------------------------------------------------------------
    def set_torque(self, torque) -> None:
        self.torque = np.asarray(torque, float).copy()
        self._outputs = None

    def set_length_rate_command(self, rate: float) -> None:
        self.length_rate_command = float(rate)

    # ---- time stepping ------------------------------------------------------------------
    def advance(self, t_end: float) -> None:
        """Integrate from self.time to t_end, stopping at every event on the way. Atomic: if
        the motion diverges on the way, the model is left as it was, and raises."""
        if not (math.isfinite(t_end) and t_end > self.time):
            raise ValueError(f"end time {t_end} must be after the current time {self.time}")
        substeps = (t_end - self.time) / self.substep()
        if self.integrator == Integrator.RK4 and substeps > MAX_SUBSTEPS_PER_ADVANCE:
            raise ValueError(f"a step of {t_end - self.time:.6g} s needs {substeps:.3g} RK4 "
                             f"sub-steps (at most {MAX_SUBSTEPS_PER_ADVANCE:.0e} per call): "
                             "take shorter communication steps")
        before = self.snapshot()
        try:
            self._advance(t_end)
        except BaseException:  # an interrupt too (Ctrl-C in a notebook): never half-stepped
            self.restore(before)
            raise

    def _advance(self, t_end: float) -> None:
        p = self.params
        if p.mode == Mode.EXTERNAL_RATE:
            self.pieces = deployment.held_rate(self.time, t_end, self.length(),
                                               self.length_rate_command)
            self._step[0] = 0.0  # l' may jump here: an event
        while self.time < t_end:
            piece = deployment.piece_at(self.pieces, self.time)
            event, insertion = self._next_stop(piece)
            stop = min(t_end, event)
            if stop <= self.time:  # an event exactly now: handled below without moving
                stop = self.time
            else:
                self._integrate(self.time, stop, piece)
                self.time = stop
            if stop == insertion or stop == piece.t_end:
                self._step[0] = 0.0  # the motion is not smooth here: restart small
            if stop == insertion:
                self._insert_particle(piece)
            self._check_deployable(piece)
            if stop == self.time and stop == t_end:
                break
        self.time = t_end
        self._outputs = None

    def _integrate(self, t0: float, t1: float, piece: deployment.LengthPiece) -> None:
        omega_h = None
        if self.integrator == Integrator.ROS34PW2 and self.insertions_ahead():
            omega_h = ROS34_RK4_OMEGA_H  # RK4 through the insertions' transients
        elif self.integrator != Integrator.RK4:
            self._integrate_adaptive(t0, t1, piece)
            return
        steps = max(1, math.ceil((t1 - t0) / self.substep(omega_h) - 1e-9))
        self.step_counts[0] += steps
        self.step_counts[2] += 4 * steps
        if self._lib is None:
            self._integrate_reference(t0, t1, steps, piece)
            return
        self._load_kernel_arrays(piece)
        y, masses, constants, piece_p, work, _ = self._pointers()
        status = self._lib.tether_rk4(t0, t1, steps, y, self.n, masses, constants, piece_p,
                                      int(self.dense), work)
        if status:
            raise SimulationError(f"state not finite after t = {t0 + status * (t1 - t0) / steps}"
                                  " s (the tether motion diverged)")

    def _integrate_adaptive(self, t0: float, t1: float, piece: deployment.LengthPiece) -> None:
        """The embedded pair, or ROS34PW2, in the kernel from t0 exactly to t1 (docs:
        Integrator)."""
        self._load_kernel_arrays(piece)
        y, masses, constants, piece_p, work, _ = self._pointers()
        step, tolerances, counts = self._adaptive_pointers
        args = (t0, t1, step, tolerances, y, self.n, masses, constants, piece_p,
                int(self.dense), work, counts)
        if self.integrator == Integrator.ROS34PW2:
            status = self._lib.tether_rosenbrock(*args)
        else:
            status = self._lib.tether_adaptive(self.integrator - 1, *args)
        if status:
            reached = self.step_counts[3]
            why = {1: "the state is not finite (the tether motion diverged)",
                   2: f"the step fell to {self._step[0]:.3g} s (the motion is not smooth "
                      "there, or diverged)",
                   3: f"more than {MAX_ADAPTIVE_STEPS:.0e} steps in one call (take shorter "
                      "communication steps, or loosen rtol)"}[status]
            name = self.integrator.name.lower()
            raise SimulationError(f"{name} stopped at t = {reached} s: {why}")

    def _integrate_reference(self, t0, t1, steps, piece) -> None:
        h = (t1 - t0) / steps
        f = self.reference_derivatives
        for s in range(steps):
            t, y = t0 + s * h, self.y
            k1 = f(t, y, piece)
            k2 = f(t + h / 2, y + h / 2 * k1, piece)
            k3 = f(t + h / 2, y + h / 2 * k2, piece)
            k4 = f(t + h, y + h * k3, piece)
            self.y = y + h / 6 * (k1 + 2 * (k2 + k3) + k4)
            self.y[9:13] /= np.linalg.norm(self.y[9:13])
            if not np.all(np.isfinite(self.y)):
                raise SimulationError(f"state not finite after t = {t + h} s")

    def reference_derivatives(self, t: float, y: np.ndarray, piece=None) -> np.ndarray:
        piece = piece or deployment.piece_at(self.pieces, t)
        ell = dynamics.LengthNow(piece.length(t), piece.rate(t), piece.acceleration(t))
        solve = dynamics.derivatives_dense if self.dense else dynamics.derivatives
        return solve(y, self.n, self.masses, self.constants, ell, self.torque)[0]

    def _load_kernel_arrays(self, piece) -> None:
        """The inputs that change: the torque and the length law's current piece."""
        self._kernel_constants[13:16] = self.torque
        self._piece_array[:] = (piece.t0, piece.a, piece.b, piece.c, piece.d)

    def _observe_kernel(self) -> Outputs:
        self._load_kernel_arrays(deployment.piece_at(self.pieces, self.time))
        y, masses, constants, piece_p, _, ydot = self._pointers()
        self._lib.tether_observe(self.time, y, self.n, masses, constants, piece_p, ydot,
                                 self._observed_p)
        o = self._observed
        tension = float(o[0])
        return Outputs(
            time=self.time, tension=tension, length=self.length(),
            length_rate=self.length_rate(), n_particles=self.n, in_plane_angle=float(o[1]),
            out_of_plane_angle=float(o[2]), slack=tension < 0.0, slack_segments=int(o[4]),
            constraint_error=float(o[3]), omega=self.y[0:3].copy(),
            attitude=frames.Attitude(*(float(x) for x in o[5:11])),
            payload_lvlh=o[11:14].copy(), spring_tensions=None)

    def _pointers(self) -> tuple:
        """C pointers to the arrays the kernel reads, rebuilt only when an array is replaced
        (insertion, restore): making one costs microseconds."""
        if self._pointer_owners[:2] != (id(self.y), id(self.masses)):
            dim = self.y.size
            need = {Integrator.RK4: 5 * dim, Integrator.DOPRI5: 10 * dim,
                    Integrator.DOP853: 16 * dim,
                    Integrator.ROS34PW2: 8 * dim + 40 * self.n}[self.integrator]
            self._work = np.empty(need + ((8 + 3 * self.n) ** 2 if self.dense else 0))
            self._ydot = np.empty(dim)
            self._pointer_owners = (id(self.y), id(self.masses), self.y, self.masses)
            self._pointer_cache = tuple(kernel.pointer(a) for a in (
                self.y, self.masses, self._kernel_constants, self._piece_array, self._work,
                self._ydot))
        return self._pointer_cache

    def kernel_derivatives(self, t: float, y: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """dy/dt and tau from the compiled kernel (for tests and outputs)."""
        self._load_kernel_arrays(deployment.piece_at(self.pieces, t))
        y_p, masses, constants, piece_p, work, ydot_p = self._pointers()
        if y is not None:
            y = np.ascontiguousarray(y, dtype=float)
            y_p = kernel.pointer(y)
        args = (t, y_p, self.n, masses, constants, piece_p, ydot_p)
        if self.dense:
            tau = self._lib.tether_derivatives_dense(*args, work)
        else:
            tau = self._lib.tether_derivatives(*args)
        return self._ydot.copy(), tau

    # ---- events -------------------------------------------------------------------------
    def _next_stop(self, piece: deployment.LengthPiece) -> tuple[float, float]:
        """(the next event, the next insertion) on `piece`, the length law's piece now: the
        piece's end (a join, l = l1, l = l2, L) or the next insertion (l = n Ls + delta),
        whichever comes first; math.inf for none. `_advance` stops there."""
        p = self.params
        insertion = math.inf
        if self.n < p.n_segments:
            insertion = piece.time_of(self.n * p.segment_length + p.insertion_offset)
        return min(piece.t_end, insertion), insertion

    def next_event_time(self, rate: float | None = None) -> float:
        """The model time of the next event strictly after now (math.inf if none is ahead),
        where `advance` will stop: a join of the length law or a particle insertion. In
        EXTERNAL_RATE mode, the insertion under `rate` (default: the command set last)
        held from now: the piece the next `advance` builds if that is its command, so the
        same instant to the bit (none for a rate <= 0: no insertion while retrieving)."""
        piece = deployment.piece_at(self.pieces, self.time)
        if self.params.mode == Mode.EXTERNAL_RATE:
            held = self.length_rate_command if rate is None else float(rate)
            piece = deployment.held_rate(self.time, math.inf, self.length(), held)[0]
            return self._next_stop(piece)[0]
        # A function of the piece and n alone: kept while both stay (the FMU asks twice per
        # step, and the answer costs as much as 5 % of a step). The cache holds the piece
        # itself, so a restored or new piece can never pass for it.
        cached = self._event_cache
        if cached is not None and cached[0] is piece and cached[1] == self.n:
            return cached[2]
        event = self._next_stop(piece)[0]
        self._event_cache = (piece, self.n, event)
        return event

    def _insert_particle(self, piece: deployment.LengthPiece) -> None:
        """TETHER.md's insertion: a particle of mass ms at delta from P0 on the line P0->P1,
        paying out at l' with the tether; the old P1 becomes P2. Nothing else changes."""
        p = self.params
        w, vC, _, _, _V, Q = dynamics.split(self.y, self.n)
        unit = Q[0] / norm(Q[0])
        q_new = p.insertion_offset * unit
        v_new = vC + cross(w, self.constants.exit_offset + q_new) + (
            piece.rate(self.time) * unit)
        body = self.y[:dynamics.BODY_STATES]
        self.y = np.concatenate([body, v_new, q_new, self.y[dynamics.BODY_STATES:]])
        self.masses = np.concatenate([[p.segment_mass], self.masses])
        self.n += 1
        self._outputs = None

    def _check_deployable(self, piece) -> None:
        y4 = self.length() - (self.n - 1) * self.params.segment_length
        if y4 <= 0.5 * self.params.insertion_offset:
            raise SimulationError(f"the deploying segment is {y4:.3g} m long: retrieval past a "
                                  "particle is not modelled")

    # ---- observation --------------------------------------------------------------------
    def length(self, t: float | None = None) -> float:
        t = self.time if t is None else t
        return deployment.piece_at(self.pieces, t).length(t)

    def length_rate(self) -> float:
        if self.params.mode == Mode.EXTERNAL_RATE:
            return self.length_rate_command if self.time > 0 else 0.0
        return deployment.piece_at(self.pieces, self.time).rate(self.time)

    def derivatives_and_tau(self) -> tuple[np.ndarray, float]:
        if self._lib is not None:
            return self.kernel_derivatives(self.time)
        piece = deployment.piece_at(self.pieces, self.time)
        ell = dynamics.LengthNow(piece.length(self.time), piece.rate(self.time),
                                 piece.acceleration(self.time))
        return dynamics.derivatives(self.y, self.n, self.masses, self.constants, ell,
                                    self.torque)

    def outputs(self) -> Outputs:
        if self._outputs is None:
            self._outputs = self._observe_kernel() if self._lib is not None else self._observe()
        return self._outputs

    def spring_tensions(self) -> np.ndarray:
        """Tension in each segment spring (P1-P2 first), N."""
        Q = dynamics.split(self.y, self.n)[5]
        stretch = np.sqrt(np.square(np.diff(Q, axis=0)).sum(axis=1)) - self.constants.segment_length
        return self.constants.spring_stiffness * np.maximum(stretch, 0.0)

    def _observe(self) -> Outputs:
        """The outputs by frames.py and numpy: the reference for tether_observe in C."""
        ydot, tau = self.derivatives_and_tau()
        w, vC, rC, _, _V, Q = dynamics.split(self.y, self.n)
        c = self.constants
        q1 = Q[0]
        axes = frames.lvlh_axes(rC, vC)
        accel_C = ydot[3:6] + cross(w, vC)  # inertial acceleration, body axes
        relative_rate = w - frames.lvlh_rate(rC, vC, accel_C)
        to_payload = axes @ (c.exit_offset + Q[-1])
        stretch = np.sqrt(np.square(np.diff(Q, axis=0)).sum(axis=1)) - c.segment_length
        y4 = self.length() - (self.n - 1) * c.segment_length
        tension = float(tau * norm(q1))
        return Outputs(
            time=self.time, tension=tension, length=self.length(),
            length_rate=self.length_rate(), n_particles=self.n,
            in_plane_angle=math.atan2(to_payload[1], -to_payload[0]),
            out_of_plane_angle=math.atan2(to_payload[2], math.hypot(to_payload[0],
                                                                    to_payload[1])),
            slack=tension < 0.0, slack_segments=int(np.sum(stretch <= 0.0)),
            constraint_error=float(q1 @ q1 - y4 * y4), omega=w.copy(),
            attitude=frames.attitude(axes, relative_rate), payload_lvlh=to_payload,
            spring_tensions=c.spring_stiffness * np.maximum(stretch, 0.0))

    def energy(self) -> float:
        return dynamics.energy(self.y, self.n, self.masses, self.constants)

    def angular_momentum(self) -> np.ndarray:
        return dynamics.angular_momentum(self.y, self.n, self.masses, self.constants)

    def linear_momentum(self) -> np.ndarray:
        return dynamics.linear_momentum(self.y, self.n, self.masses, self.constants)

    # ---- state save and restore (FMI get/set FMU state) ---------------------------------
    def snapshot(self) -> dict:
        return {"time": self.time, "y": self.y.copy(), "n": self.n,
                "masses": self.masses.copy(), "pieces": list(self.pieces),
                "torque": self.torque.copy(), "length_rate_command": self.length_rate_command,
                "step": self._step.copy()}

    def restore(self, snap: dict) -> None:
        snap = copy.deepcopy(snap)
        self.time, self.y, self.n = snap["time"], snap["y"], snap["n"]
        self.masses, self.pieces = snap["masses"], snap["pieces"]
        self.torque, self.length_rate_command = snap["torque"], snap["length_rate_command"]
        # the adaptive step and the controller's memory: a repeated step repeats
        self._step[:] = snap.get("step", 0.0)
        self._outputs = None
