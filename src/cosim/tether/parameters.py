"""Parameters of the tether/spacecraft model, with the note's run as defaults.

All SI. Values marked *chosen* are not in the note; TETHER.md gives the reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum

from cosim.constants import MU_EARTH, NAUTICAL_MILE, R_EARTH


class Integrator(IntEnum):
    """How the equations are stepped (docs/tether-model.md, Integrator)."""

    RK4 = 0  # classical RK4 at a fixed step set by the chain's highest mode: the reference
    DOPRI5 = 1  # Dormand-Prince 5(4), error-controlled by rtol and atol, steps up to max_step
    DOP853 = 2  # Hairer's 8(5,3) pair, the same control: fewer steps at tight tolerances
    # ROS34PW2, a W-method with the springs implicit, its factorisation kept across steps;
    # RK4 at omega_max h = 2 while particles are still to come (TetherModel); for a damped
    # chain only (segment_damping > 0)
    ROS34PW2 = 3

    @classmethod
    def of(cls, value: str | int) -> Integrator:
        """From its name ("rk4", "dopri5") or its number (the FMU's parameter)."""
        if isinstance(value, str):
            return cls[value.strip().upper()]
        if float(value) != int(value):
            raise ValueError(value)
        return cls(int(value))


INTEGRATORS = ", ".join(f"{m.name.lower()} ({m.value})" for m in Integrator)


class Mode(IntEnum):
    """How the deployed length is driven."""

    RATE_LAW = 0  # the note's Eq. (23): exponential, constant, then decaying rate
    STATIONKEEPING = 1  # dl/dt = 0 at `stationkeeping_length`, tether laid out at t = 0
    EXTERNAL_RATE = 2  # dl/dt from an input, held over each communication step


@dataclass
class TetherParameters:
    # Orbit and deployment law
    alpha: float = 0.7  # deployment rate factor of Eq. (23)
    orbit_altitude: float = 600.0 * NAUTICAL_MILE  # m, circular
    # Spacecraft B
    spacecraft_mass: float = 272.0  # kg
    inertia_1: float = 41.0  # kg m^2, principal, about b1
    inertia_2: float = 542.0
    inertia_3: float = 542.0
    exit_offset_1: float = -1.0  # m, tether exit point P0 from C in body axes
    exit_offset_2: float = 0.0
    exit_offset_3: float = 0.0
    # Tether and payload
    payload_mass: float = 45.0  # kg
    tether_length: float = 1000.0  # m, L
    tether_mass: float = 21.8  # kg, *chosen* so the chain's second mode is the note's 1.36 Hz
    n_segments: int = 4  # n_max
    segment_stiffness: float = 373.0  # N/m for the default n_segments; EA is kept for others
    segment_damping: float = 0.0  # N s/m per segment (the note has none)
    # Deployment law and constraint stabilisation
    l1: float = 250.0  # m, end of the exponential phase
    l2: float = 750.0  # m, end of the constant-rate phase
    kv: float = 5.0  # 1/s, Baumgarte velocity gain
    kp: float = 6.32  # 1/s^2, Baumgarte position gain
    initial_length: float = 1.0  # m, *chosen*
    insertion_offset: float = 0.1  # m, delta, *chosen*
    mode: Mode = Mode.RATE_LAW
    stationkeeping_length: float = 1000.0  # m
    initial_in_plane_angle: float = 0.0  # rad, tilt of the laid-out tether (positive leading)
    initial_out_of_plane_angle: float = 0.0  # rad, its tilt towards the orbit normal
    initial_in_plane_rate: float = 0.0  # rad/s, of the tether line relative to LVLH
    initial_out_of_plane_rate: float = 0.0  # rad/s, likewise
    # Integration
    max_substep: float = 0.02  # s, bound of the internal RK4 step (also set by the dynamics)
    rk4_omega_h: float = 0.1  # omega_max h of RK4's step: its step rule (docs: Integrator)
    integrator: str = "rk4"  # or "dopri5", "dop853", "ros34pw2" (a name, or its number)
    rtol: float = 1e-11  # relative tolerance of the adaptive step (docs: Integrator, the norm)
    atol: float = 1e-11  # absolute tolerance, in each state component's SI unit (m, m/s, rad/s)
    max_step: float = 5.0  # s, bound of the adaptive step

    # RK4 is stable on the imaginary axis up to omega h = 2 sqrt(2) = 2.83; 2.8 keeps a margin
    # (omega_max bounds the chain's top mode from above).
    RK4_OMEGA_H_MAX = 2.8

    # The note's stiffness is per segment for 4 segments; this keeps EA when n changes.
    REFERENCE_SEGMENTS = 4

    @property
    def axial_stiffness(self) -> float:
        """EA in N, from the per-segment stiffness given for REFERENCE_SEGMENTS segments."""
        return self.segment_stiffness * self.tether_length / self.REFERENCE_SEGMENTS

    @property
    def segment_length(self) -> float:
        return self.tether_length / self.n_segments

    @property
    def spring_stiffness(self) -> float:
        """k_s of one segment for the actual n_segments, EA / Ls."""
        return self.axial_stiffness / self.segment_length

    @property
    def segment_mass(self) -> float:
        return self.tether_mass / self.n_segments

    @property
    def orbit_radius(self) -> float:
        return R_EARTH + self.orbit_altitude

    @property
    def orbit_rate(self) -> float:
        return math.sqrt(MU_EARTH / self.orbit_radius**3)

    @property
    def inertia(self) -> tuple[float, float, float]:
        return (self.inertia_1, self.inertia_2, self.inertia_3)

    @property
    def exit_offset(self) -> tuple[float, float, float]:
        return (self.exit_offset_1, self.exit_offset_2, self.exit_offset_3)

    def problems(self) -> list[str]:
        """What is wrong with these values, in words; empty when they can be run."""
        out = self._integrator_problems()
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != "integrator" and not math.isfinite(float(value)):
                out.append(f"{f.name} = {value} is not finite")
        if out:
            return out
        positive = [
            "orbit_altitude", "spacecraft_mass", "inertia_1", "inertia_2", "inertia_3",
            "payload_mass", "tether_length", "segment_stiffness", "l1", "kv", "kp",
            "initial_length", "insertion_offset", "max_substep", "rtol", "atol", "max_step",
        ]
        out += [f"{name} = {getattr(self, name)} must be > 0"
                for name in positive if getattr(self, name) <= 0]
        if self.tether_mass < 0 or self.segment_damping < 0 or self.alpha < 0:
            out.append("tether_mass, segment_damping and alpha must be >= 0")
        if not 0 < self.rk4_omega_h <= self.RK4_OMEGA_H_MAX:
            out.append(f"rk4_omega_h = {self.rk4_omega_h} must be in (0, "
                       f"{self.RK4_OMEGA_H_MAX}] (RK4 is unstable on the imaginary axis past "
                       "omega h = 2 sqrt 2)")
        if Integrator.of(self.integrator) == Integrator.ROS34PW2:
            if self.segment_damping == 0:
                out.append("integrator ros34pw2 needs segment_damping > 0 (undamped, its "
                           "error test follows the chain's artefact modes and it is slower "
                           "than rk4)")
            if self.n_segments < 4:
                    out.append(f"integrator ros34pw2 needs n_segments >= 4, not "
                           f"{self.n_segments} (with 1-3 segments the springs are not "
                           "stiff, and its constraint drift puts the tension up to 1e-3 off "
                           "at rtol 1e-10: use dop853)")
        if 0 < self.rtol < 1e-13:
            out.append(f"rtol = {self.rtol} must be >= 1e-13 (below it the step is roundoff)")
        if int(self.n_segments) != self.n_segments or not 1 <= self.n_segments <= 1000:
            out.append(f"n_segments = {self.n_segments} must be a whole number in 1..1000")
        if int(self.mode) not in {m.value for m in Mode}:
            out.append(f"mode = {self.mode} must be 0 (rate law), 1 (stationkeeping) or 2 "
                       "(external rate)")
        if out:
            return out
        i1, i2, i3 = self.inertia
        if i1 + i2 < i3 or i2 + i3 < i1 or i3 + i1 < i2:
            out.append(f"inertias ({i1}, {i2}, {i3}) violate the triangle inequality")
        if not self.l1 <= self.l2 <= self.tether_length:
            out.append(f"need l1 <= l2 <= tether_length, got {self.l1}, {self.l2}, "
                       f"{self.tether_length}")
        if self.insertion_offset >= self.segment_length:
            out.append(f"insertion_offset = {self.insertion_offset} must be below the segment "
                       f"length {self.segment_length}")
        start = self.stationkeeping_length if self.mode == Mode.STATIONKEEPING else (
            self.initial_length)
        if abs(self.initial_out_of_plane_angle) > 0.5 * math.pi:
            out.append(f"initial_out_of_plane_angle = {self.initial_out_of_plane_angle} rad "
                       "must be within +-pi/2 (the angle from the orbit plane)")
        if not self.insertion_offset < start <= self.tether_length:
            out.append(f"starting length {start} must be in (insertion_offset, tether_length]")
        if self.spacecraft_mass + self.tether_mass + self.payload_mass <= 0:
            out.append("total mass must be > 0")
        return out

    def _integrator_problems(self) -> list[str]:
        try:
            Integrator.of(self.integrator)
        except (KeyError, ValueError, TypeError, AttributeError, OverflowError):
            return [f"integrator = {self.integrator!r} must be one of {INTEGRATORS}"]
        return []

    def check(self) -> None:
        problems = self.problems()
        if problems:
            raise ValueError("; ".join(problems))
