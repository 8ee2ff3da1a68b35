"""TetherSpacecraft FMU: spacecraft B deploying a tethered payload (cosim.tether)."""

from __future__ import annotations

import math
import operator

from pythonfmu import Fmi2Variability
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial

from cosim.fmi.slave import CosimSlave, Integer, finite, non_negative, one_of, positive
from cosim.tether import TetherModel, TetherParameters
from cosim.tether.parameters import Integrator

# name, unit, description, check (all bound to TetherParameters fields of the same name)
PARAMETERS = [
    ("alpha", None, "deployment rate factor of the rate law (note's Eq. 23)", non_negative),
    ("orbit_altitude", "m", "circular orbit altitude of C", positive),
    ("spacecraft_mass", "kg", "mass of spacecraft B", positive),
    ("inertia_1", "kg.m2", "principal inertia of B about b1", positive),
    ("inertia_2", "kg.m2", "principal inertia of B about b2", positive),
    ("inertia_3", "kg.m2", "principal inertia of B about b3", positive),
    ("exit_offset_1", "m", "tether exit point P0 from C, b1", finite),
    ("exit_offset_2", "m", "tether exit point P0 from C, b2", finite),
    ("exit_offset_3", "m", "tether exit point P0 from C, b3", finite),
    ("payload_mass", "kg", "payload mass", positive),
    ("tether_length", "m", "fully deployed tether length L", positive),
    ("tether_mass", "kg", "tether mass (assumed 21.8 kg: gives the note's 1.36 Hz)",
     non_negative),
    ("segment_stiffness", "N/m", "stiffness of one of 4 segments; EA is kept for other counts",
     positive),
    ("segment_damping", "N.s/m", "viscous damping per segment", non_negative),
    ("l1", "m", "end of the exponential phase", positive),
    ("l2", "m", "end of the constant-rate phase", positive),
    ("kv", "1/s", "Baumgarte velocity gain", positive),
    ("kp", "1/s2", "Baumgarte position gain", positive),
    ("initial_length", "m", "deployed length at t = 0 (modes 0 and 2)", positive),
    ("insertion_offset", "m", "distance from P0 at which a particle is inserted", positive),
    ("stationkeeping_length", "m", "length held in mode 1 (tether laid out at t = 0)",
     positive),
    ("initial_in_plane_angle", "rad", "in-plane tilt of the laid-out tether, positive leading",
     finite),
    ("initial_out_of_plane_angle", "rad",
     "out-of-plane tilt of the laid-out tether, positive towards the orbit normal", finite),
    ("initial_in_plane_rate", "rad/s",
     "in-plane rate of the laid-out tether line relative to LVLH, positive leading", finite),
    ("initial_out_of_plane_rate", "rad/s",
     "out-of-plane rate of the laid-out tether line relative to LVLH", finite),
    ("max_substep", "s", "upper bound of the internal RK4 step", positive),
    ("rk4_omega_h", None, "RK4 step rule: omega h of the fastest mode (0.1; at most 2.8)",
     lambda value: positive(value) or (
         None if value <= TetherParameters.RK4_OMEGA_H_MAX else
         f"must be <= {TetherParameters.RK4_OMEGA_H_MAX} (RK4 is unstable past 2 sqrt 2)")),
    ("rtol", None, "relative tolerance of the adaptive integrators (1, 2 and 3)", positive),
    ("atol", None, "absolute tolerance of the adaptive integrators, in each state's SI unit",
     positive),
    ("max_step", "s", "upper bound of the adaptive integrators' step", positive),
]


# docs/fmi-contract.md, "Announced events": the value when no event is ahead (finite, so
# CSV files and plots stay finite)
NO_EVENT = 1e300
# a step ending this close to the announced event (relative, floor 1 s) ends at it: the
# start time's offset can cost the sum start + event time an ulp
EVENT_SNAP = 1e-12

ANGLES = ("roll", "pitch", "yaw")
ATTITUDE = (*ANGLES, *(f"rate_{name}" for name in ANGLES))  # the Attitude fields, in order
ATTITUDE_OF = operator.attrgetter(*(f"attitude.{name}" for name in ATTITUDE))  # Outputs ->


class TetherSpacecraft(CosimSlave):
    author = "cosim"
    description = ("Spacecraft B with a lumped-mass tether deployed by a rate law "
                   "(Banerjee's note): tension, libration, and B's attitude relative to LVLH")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=21600.0, step_size=0.5)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = TetherParameters(integrator=Integrator.RK4.value)  # FMI: an Integer
        self.torque = [0.0, 0.0, 0.0]
        self.length_rate_command = 0.0
        for name, unit, text, check in PARAMETERS:
            self.parameter(name, self.params, name, unit, text, check)
        self.parameter("n_segments", self.params, "n_segments", None,
                       "segments when fully deployed (n_max)", positive, integer=True)
        self.parameter("mode", self.params, "mode", None,
                       "0 rate law, 1 stationkeeping, 2 external rate", one_of(0, 1, 2),
                       integer=True)
        self.parameter("integrator", self.params, "integrator", None,
                       "0 fixed-step RK4 (the reference), 1 adaptive Dormand-Prince 5(4), "
                       "2 adaptive DOP853, 3 ROS34PW2 (springs implicit; RK4 at omega h = 2 "
                       "until all particles are out; needs segment_damping > 0)",
                       one_of(*(m.value for m in Integrator)), integer=True)
        for axis in range(3):
            self.input(f"torque_{axis + 1}", *self.item(self.torque, axis), "N.m",
                       f"external torque on B about b{axis + 1}")
        self.input("length_rate_command", *self.attribute(self, "length_rate_command"), "m/s",
                   "deployment rate in mode 2, held over each step")
        self._declare_outputs()

    def _declare_outputs(self) -> None:
        def out():
            return self.core.outputs()  # computed once per step by the core
        self.output("tension", lambda: out().tension, "N", "tether tension at the exit")
        self.output("length", lambda: out().length, "m", "deployed length l")
        self.output("length_rate", lambda: out().length_rate, "m/s", "deployment rate dl/dt")
        self.output("n_particles", lambda: out().n_particles, None, "particles deployed",
                    kind=Integer)
        self.output("in_plane_angle", lambda: out().in_plane_angle, "rad",
                    "C to payload from the local nadir, in the orbit plane, positive leading")
        self.output("out_of_plane_angle", lambda: out().out_of_plane_angle, "rad",
                    "C to payload out of the orbit plane, positive towards the orbit normal")
        self.output("slack", lambda: float(out().slack), None,
                    "1 when the exit tension is negative (a real tether would go slack)")
        self.output("slack_segments", lambda: out().slack_segments, None,
                    "segment springs unloaded now", kind=Integer)
        self.output("constraint_error", lambda: out().constraint_error, "m2",
                    "deployment constraint violation e = |q1|^2 - y4^2")
        for axis in range(3):
            self.output(f"omega_{axis + 1}", lambda a=axis: out().omega[a], "rad/s",
                        f"inertial angular velocity of B, b{axis + 1}")
        # the attitude feeds the ACS and the pointing loops: its six values in one call
        attitude = iter(self.shared(self._attitude, len(ATTITUDE)))
        for name in ANGLES:
            self.output(f"att_{name}", next(attitude), "rad",
                        f"{name} of B relative to LVLH (3-2-1: pitch, roll, yaw)")
        for name in ANGLES:
            self.output(f"rate_{name}", next(attitude), "rad/s",
                        f"{name} rate of B relative to LVLH, body axis")
        for axis, text in enumerate(("zenith", "along-track", "orbit normal")):
            self.output(f"payload_lvlh_{axis + 1}", lambda a=axis: out().payload_lvlh[a], "m",
                        f"payload position relative to C, LVLH {text}")
        # mode 2: the insertion under the rate command as set now, held (docs/fmi-contract.md,
        # "Announced events"): a function of that input, so declared as depending on it
        self.output("next_event_time", self._next_event_time, "s",
                    "time of the next particle insertion or join of the length law, strictly "
                    "after now (mode 2: under length_rate_command as set now, held); 1e300 "
                    "if none", depends_on=["length_rate_command"],
                    variability=Fmi2Variability.discrete, initial=Fmi2Initial.calculated)

    def _attitude(self) -> tuple[float, ...]:
        return ATTITUDE_OF(self.core.outputs())

    def _next_event_time(self) -> float:
        # model time, from the start time; mode 2: the command the next step will hold
        event = self.core.next_event_time(self.length_rate_command)
        return self.start_time + event if event < math.inf else NO_EVENT

    # ---- the core -----------------------------------------------------------------------
    def build_core(self) -> TetherModel:
        return TetherModel(self.params)

    def advance(self, current_time: float, step_size: float) -> None:
        # the model's clock starts at the experiment's start time: the deployment begins then
        model = self.core
        model.set_torque(self.torque)
        model.set_length_rate_command(self.length_rate_command)
        t_end = current_time + step_size - self.start_time
        event = model.next_event_time()
        if abs(t_end - event) <= EVENT_SNAP * max(1.0, abs(t_end)):
            t_end = event  # the host stepped to the announced event: land on it exactly
        model.advance(t_end)

    # Rollback: the integrator's state by the core's own snapshot (it holds the kernel)
    def save_core(self):
        return None if self.core is None else self.core.snapshot()

    def restore_core(self, saved) -> None:
        if saved is None:
            self.core = None
        else:
            self._core().restore(saved)
