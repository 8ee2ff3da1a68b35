"""Property-based tests of the FMI contract (hypothesis): random sequences of FMI calls with
random values, non-finite and extreme ones included, on every project FMU and its FMI 3
twin, against a model of the standard's co-simulation state machine (FMI 2.0's, or FMI
3.0's: Instantiated, Initialization Mode, Step Mode, Terminated; no setupExperiment, the
experiment's times in fmi3EnterInitializationMode; fmi3GetFloat64/Int32/Boolean; setting
the independent variable `time` refused), on the bridge that keeps it (the `fmu_bridge`
fixture: cosim's; pythonfmu's binary turns the slaves' refusals into fmi2Fatal). The
instances are made without eventModeUsed, so FMI 3's Event Mode and Configuration Mode
calls (fmi3EnterEventMode, fmi3EnterStepMode, fmi3UpdateDiscreteStates,
fmi3Enter/ExitConfigurationMode) are drawn as calls that are refused in every mode
(test_fmi3.py runs Event Mode). FMI 3 runs as many examples as FMI 2 (`EXAMPLES`; each
standard's 7 FMUs take about 25 s here).

Two instances run side by side: the subject gets every call, the shadow only the calls the
subject accepted. The properties:
- no crash, no hang, no Fatal: every status is OK or Error (fmi2 or fmi3: the same numbers);
- a call the standard does not allow in the current state (or at another communication
  point, or with a non-finite value) is Error;
- every read of the subject's outputs, Real, Integer and Boolean, gives the Python slave's
  own answer: right after each fmi2Get* (fmi3Get*) the slave object behind the subject (the one the
  bridge created in this process) is asked the same get_real/get_integer/get_boolean
  directly, and the status (fmi2Error: it raised) and the values must be the same, to the
  bit. The bridge's output buffer (docs/fmi-bridge.md: outputs read after a step only if
  asked for since the step before, feedthrough outputs stale after a set, shared getters
  filling outputs not asked for, Integer and Boolean outputs in the buffer too) is so
  checked against the slave in whatever order the host reads: after every call the machine
  reads a drawn plan of outputs (none, a few, some twice, of any type, in any order, in one
  Get call or several) or the example's habit (one plan drawn at the start and
  repeated, as a master reads the same outputs at every step); sets are read around (a plan
  before the set, one after it) and steps in a run in between;
- after any refused call the subject gives the same results as the shadow, which never
  received it, to the bit (the same reads on the shadow, and every output read on both at
  the end of each sequence).
"""

from __future__ import annotations

import gc
import itertools
import math
import random
import weakref

import pytest
from fmi_contract import CASES, ERROR, KIND, NAMES, OK, STANDARDS, Instance, path_of
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    precondition,
    rule,
)

pytestmark = pytest.mark.usefixtures("fmu_bridge")  # every test on each contract bridge

INSTANTIATED, INITIALIZATION, STEP, TERMINATED = range(4)
EXAMPLES = 50  # per FMU and standard; each runs up to STEPS calls on two instances
STEPS = 30
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 1e-3, 100.0, 1e308, -1e308, 5e-324, math.nan,
           math.inf, -math.inf]
INTEGERS = [-2**31, -1, 0, 1, 2, 3, 4, 2**31 - 1]
COUNTS: dict[str, dict[str, int]] = {}  # name -> outcome -> calls (reported at the end)
_names = itertools.count()
KINDS = ("Real", "Integer", "Boolean")
READ = 6  # value references in one random Get call, at most (the tether has 21 outputs)
RANDOM_PLANS = 40


# ---- the Python slave behind an instance --------------------------------------------------
# The bridge creates the slave object in this interpreter (FMPy's host is this Python), at
# fmi2Instantiate and again at each fmi2Reset. Its class (in the FMU's bundled slave module)
# gets a recording __init__ the first time one of its objects is found; the slave of an
# instance is then the last one created with that instance name.
_SLAVES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_RECORDING: set[type] = set()


def _record_instances(cls: type) -> None:
    original = cls.__init__

    def recording_init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        _SLAVES[self.instance_name] = self

    cls.__init__ = recording_init
    _RECORDING.add(cls)


def is_slave(o) -> bool:
    """A pythonfmu slave (no attribute of `o` is asked: a ctypes library would look it up)."""
    return any(c.__name__ == "Fmi2Slave" for c in type(o).__mro__)


def python_slave(instance_name: str):
    """The slave object the bridge calls for this FMI instance."""
    slave = _SLAVES.get(instance_name)
    if slave is None:  # a class not seen yet (the first instance, or a module imported again)
        found = [o for o in gc.get_objects() if is_slave(o)
                 and o.__dict__.get("instance_name") == instance_name]
        assert len(found) == 1, f"{instance_name}: {len(found)} slave objects"
        slave = _SLAVES[instance_name] = found[0]
        if type(slave) not in _RECORDING:
            _record_instances(type(slave))
    return slave


def slave_answer(instance_name: str, kind: str, vrs: list[int]) -> tuple[int, list | None]:
    """The slave's own get_<kind>(vrs): fmi2OK and the values, or fmi2Error if it raised (a
    refusal: the slave logs it and raises). Getters only read (the CosimSlave contract), so
    asking changes nothing the bridge or the host could see."""
    getter = getattr(python_slave(instance_name), f"get_{kind.lower()}")
    try:
        return OK, list(getter(vrs))
    except Exception:
        return ERROR, None


def comparable(kind: str, answer: tuple[int, list | None]) -> tuple[int, list | None]:
    """Reals by their bits (-0.0 is not 0.0, a NaN is a NaN); Booleans as truth values (FMPy
    gives 0/1, the slave True/False); Integers as they are."""
    status, values = answer
    if values is None:
        return status, None
    convert = {"Real": float.hex, "Integer": int, "Boolean": bool}[kind]
    return status, [convert(x) for x in values]


def read_plans(outputs: dict[str, list[int]], seed: str) -> list[tuple]:
    """Ways to read the outputs after a call, each a tuple of Get calls (type, value
    references): none; every output of a type, in order and reversed; each output alone;
    all of them, one call per type; and RANDOM_PLANS drawn here (seeded by the FMU's name):
    one to three calls, each of one type and of one to a few value references (repeats
    allowed: up to two more than the type has outputs, at most READ), in any order.
    A rule draws one of them (one choice for hypothesis: cheap to draw, shrinks to none)."""
    rng = random.Random(seed)
    kinds = [kind for kind in KINDS if outputs[kind]]
    plans: list[tuple] = [()]
    for kind in kinds:
        plans += [((kind, outputs[kind]),), ((kind, outputs[kind][::-1]),)]
        plans += [((kind, [vr]),) for vr in outputs[kind]]
    plans.append(tuple((kind, outputs[kind]) for kind in kinds))
    for _ in range(RANDOM_PLANS):
        plan = []
        for _ in range(rng.randint(1, 3)):
            kind = rng.choice(kinds)
            n = rng.randint(1, min(len(outputs[kind]) + 2, READ))
            plan.append((kind, [rng.choice(outputs[kind]) for _ in range(n)]))
        plans.append(tuple(plan))
    return plans


def outputs_of(name: str, standard: str) -> dict[str, list[int]]:
    md = read_model_description(str(path_of(name, standard)))
    return {kind: [v.valueReference for v in md.modelVariables
                   if v.causality == "output" and KIND[v.type] == kind] for kind in KINDS}


def machine_for(name: str, standard: str) -> type[RuleBasedStateMachine]:
    case = CASES[name]
    fmi3 = standard == "fmi3"
    outputs = outputs_of(name, standard)
    plans = st.sampled_from(read_plans(outputs, name))
    everything = tuple((kind, vrs) for kind, vrs in outputs.items() if vrs)
    # a third each: the example's habit, every output (read before and after a set, that
    # catches a feedthrough output served stale), a plan of the rule's own
    reads = st.one_of(st.just("habit"), st.just(everything), plans)

    class FmiCalls(RuleBasedStateMachine):
        def __init__(self):
            super().__init__()
            k = next(_names)
            self.subject = Instance(name, f"{name}-{standard}-subject-{k}", standard)
            self.shadow = Instance(name, f"{name}-{standard}-shadow-{k}", standard)
            # the master's view: an FMI 3 Float64 is a Real, an Int32 an Integer
            self.variables = list(self.subject.variables.values())
            self.mode, self.time = INSTANTIATED, 0.0
            self.states: list[tuple] = []  # (subject's, shadow's, mode, time)
            self.counts = COUNTS.setdefault(f"{name} {standard}", {})
            self.habit: tuple = ()

        def teardown(self):
            try:  # the end of the sequence: every output, once, in order
                self.read(everything)
            finally:
                self.free_all()

        def free_all(self):
            for subject_state, shadow_state, *_ in self.states:
                self.subject.do("free_state", subject_state)
                self.shadow.do("free_state", shadow_state)
            self.subject.free()
            self.shadow.free()

        def count(self, outcome: str) -> None:
            self.counts[outcome] = self.counts.get(outcome, 0) + 1

        # ---- one call on both ----------------------------------------------------------
        def both(self, what: str, method: str, *args, must_fail: bool) -> bool:
            """Call the subject; replay on the shadow if accepted. True if accepted."""
            status = self.subject.call(method, *args)
            assert status in (OK, ERROR), f"{what}: status {status}"
            if must_fail:
                assert status == ERROR, f"{what} must be refused"
            self.count(f"{method} {'ok' if status == OK else 'refused'}")
            if status == OK:
                assert self.shadow.call(method, *args) == OK, f"{what}: the shadow refused"
            return status == OK

        # ---- reads on both -------------------------------------------------------------
        def read(self, plan) -> None:
            """The Get calls of `plan` ("habit": the example's own) on both. Each of the
            subject's gives the slave's own answer, asked right after it (so after the
            bridge stored any pending input a feedthrough output needs); the shadow gives
            the same."""
            for kind, vrs in self.habit if plan == "habit" else plan:
                what = f"get{kind} {vrs} in mode {self.mode}"
                subject = comparable(kind, self.get(self.subject, kind, vrs))
                own = comparable(kind, slave_answer(self.subject.name, kind, vrs))
                shadow = comparable(kind, self.get(self.shadow, kind, vrs))
                assert subject[0] in (OK, ERROR), f"{what}: status {subject[0]}"
                if self.mode == INSTANTIATED:
                    assert subject[0] == ERROR, f"{what}: before initialisation"
                assert subject == own, f"{what}: the bridge {subject}, the slave {own}"
                assert subject == shadow, f"{what}: the subject {subject}, the shadow {shadow}"
                self.count(f"get{kind} {'ok' if subject[0] == OK else 'refused'}")

        @staticmethod
        def get(instance: Instance, kind: str, vrs: list[int]) -> tuple[int, list | None]:
            try:
                return OK, list(instance.do(f"get_{kind.lower()}", vrs))
            except FMICallException as error:
                return error.status, None

        # ---- the rules -----------------------------------------------------------------
        @initialize(in_step_mode=st.booleans(), habit=plans)
        def begin(self, in_step_mode, habit):
            """Half the sequences start in step mode: random calls rarely get there."""
            self.habit = habit
            if in_step_mode:
                self.initialize_in_order(after="habit")

        @precondition(lambda self: self.mode == INSTANTIATED)
        @rule(after=reads)
        def initialize_in_order(self, after):
            """setupExperiment (FMI 2), enter and exit, as a host does."""
            if fmi3:
                entered = self.both("enter", "enterInitializationMode", None, 0.0, None,
                                    must_fail=False)
            else:
                entered = self.both("setupExperiment", "setupExperiment", None, 0.0, None,
                                    must_fail=False)
                if entered:
                    entered = self.both("enter", "enterInitializationMode", must_fail=False)
            if not entered:
                return
            self.mode, self.time = INITIALIZATION, 0.0
            if self.both("exit", "exitInitializationMode", must_fail=False):
                self.mode = STEP
            self.read(after)

        def bad_experiment(self, start, stop) -> bool:
            return (self.mode != INSTANTIATED or not math.isfinite(start)
                    or (stop is not None and stop < start))

        starts = st.sampled_from([0.0, 0.0, 3.0, math.nan, math.inf])
        stops = st.sampled_from([None, 1e3, -1.0])
        if fmi3:  # FMI 3.0: no setupExperiment; enter takes tolerance, start and stop
            @rule(tolerance=st.sampled_from([None, 1e-6]), start=starts, stop=stops,
                  after=reads)
            def enter_initialization(self, tolerance, start, stop, after):
                if self.both(f"enter({tolerance}, {start}, {stop})",
                             "enterInitializationMode", tolerance, start, stop,
                             must_fail=self.bad_experiment(start, stop)):
                    self.mode, self.time = INITIALIZATION, start
                self.read(after)
        else:
            @rule(start=starts, stop=stops, after=reads)
            def setup_experiment(self, start, stop, after):
                if self.both("setupExperiment", "setupExperiment", None, start, stop,
                             must_fail=self.bad_experiment(start, stop)):
                    self.time = start
                self.read(after)

            @rule(after=reads)
            def enter_initialization(self, after):
                if self.both("enter", "enterInitializationMode",
                             must_fail=self.mode != INSTANTIATED):
                    self.mode = INITIALIZATION
                self.read(after)

        @rule(after=reads)
        def exit_initialization(self, after):
            if self.both("exit", "exitInitializationMode",
                         must_fail=self.mode != INITIALIZATION):
                self.mode = STEP
            self.read(after)

        @rule(data=st.data(), value=st.one_of(st.sampled_from(SPECIAL),
                                              st.floats(-10.0, 10.0)),
              before=reads, after=reads)
        def set_real(self, data, value, before, after):
            reals = [v for v in self.variables if v.type == "Real"]
            inputs = [v for v in reals if v.causality == "input"]
            # mostly inputs (in play in every mode), sometimes anything
            v = data.draw(st.sampled_from(inputs or reals) if inputs and data.draw(
                st.booleans()) else st.sampled_from(reals))
            # FMI 3's independent variable `time` is never set (FMI 3.0: fmi3Error)
            bad = (self.mode == TERMINATED or v.causality in ("output", "independent")
                   or (v.causality == "parameter" and self.mode >= STEP)
                   or not math.isfinite(value))
            self.read(before)
            self.both(f"setReal {v.name}={value}", "set_real", [v.valueReference], [value],
                      must_fail=bad)
            self.read(after)

        @rule(data=st.data(), value=st.sampled_from(INTEGERS), before=reads, after=reads)
        def set_integer(self, data, value, before, after):
            ints = [v for v in self.variables if v.type == "Integer"]
            if not ints:
                return
            v = data.draw(st.sampled_from(ints))
            bad = (self.mode == TERMINATED or v.causality == "output"
                   or (v.causality == "parameter" and self.mode >= STEP))
            self.read(before)
            self.both(f"setInteger {v.name}={value}", "set_integer", [v.valueReference],
                      [value], must_fail=bad)
            self.read(after)

        @rule(data=st.data(), value=st.booleans(), before=reads, after=reads)
        def set_boolean(self, data, value, before, after):
            bools = [v for v in self.variables if v.type == "Boolean"]
            if not bools:
                return
            v = data.draw(st.sampled_from(bools))
            bad = self.mode == TERMINATED or v.causality == "output"
            self.read(before)
            self.both(f"setBoolean {v.name}={value}", "set_boolean", [v.valueReference],
                      [value], must_fail=bad)
            self.read(after)

        @rule(when=st.sampled_from(["now", "now", "now", "ahead", "behind", "nan"]),
              factor=st.sampled_from([1.0, 1.0, 0.5, 2.0, 0.0, -1.0, math.nan, math.inf,
                                      1e308]), after=reads)
        def do_step(self, when, factor, after):
            h = case.step * factor if math.isfinite(factor) else factor
            t = {"now": self.time, "ahead": self.time + case.step,
                 "behind": self.time - case.step, "nan": math.nan}[when]
            # another communication point, beyond roundoff (1e-6 relative, wider than the
            # FMUs' own 1e-9: in between either answer is right)
            wrong_time = not abs(t - self.time) <= 1e-6 * max(1.0, abs(self.time))
            bad = self.mode != STEP or wrong_time or not (math.isfinite(h) and h > 0)
            if self.both(f"doStep({t}, {h})", "doStep", t, h, must_fail=bad):
                self.time = t + h
            self.read(after)

        @precondition(lambda self: self.mode == STEP)
        @rule(factor=st.sampled_from([1.0, 0.5]), steps=st.integers(1, 5), between=reads)
        def step_on(self, factor, steps, between):
            """Correct steps (most of a host's calls): the sequences get somewhere. The same
            reads after each, as a master's."""
            for _ in range(steps):
                h = case.step * factor
                if not self.both("doStep", "doStep", self.time, h, must_fail=False):
                    break
                self.time += h
                self.read(between)

        if fmi3:
            @rule(call=st.sampled_from(["enterEventMode", "enterStepMode",
                                        "updateDiscreteStates", "enterConfigurationMode",
                                        "exitConfigurationMode"]), after=reads)
            def outside_co_simulation_without_events(self, call, after):
                """No eventModeUsed, no structural parameters: never allowed (fmi3Error)."""
                self.both(call, call, must_fail=True)
                self.read(after)

        @rule(after=reads)
        def terminate(self, after):
            if self.both("terminate", "terminate", must_fail=self.mode != STEP):
                self.mode = TERMINATED
            self.read(after)

        @rule(after=reads)
        def reset(self, after):
            self.both("reset", "reset", must_fail=False)
            self.mode, self.time = INSTANTIATED, 0.0
            self.read(after)

        @precondition(lambda self: len(self.states) < 4)
        @rule()
        def get_state(self):
            subject_state = self.subject.do("get_state")
            shadow_state = self.shadow.do("get_state")
            self.count("getFMUstate ok")
            self.states.append((subject_state, shadow_state, self.mode, self.time))

        @precondition(lambda self: self.states)
        @rule(data=st.data(), after=reads)
        def set_state(self, data, after):
            subject_state, shadow_state, mode, time = data.draw(st.sampled_from(self.states))
            self.subject.do("set_state", subject_state)
            self.shadow.do("set_state", shadow_state)
            self.count("setFMUstate ok")
            self.mode, self.time = mode, time
            self.read(after)

        @precondition(lambda self: self.states)
        @rule(data=st.data())
        def free_state(self, data):
            index = data.draw(st.integers(0, len(self.states) - 1))
            subject_state, shadow_state, *_ = self.states.pop(index)
            self.subject.do("free_state", subject_state)
            self.shadow.do("free_state", shadow_state)
            self.count("freeFMUstate ok")

    FmiCalls.__name__ = f"FmiCalls{name}{standard.upper()}"
    return FmiCalls


@pytest.mark.parametrize("standard", STANDARDS)
@pytest.mark.parametrize("name", NAMES)
def test_random_fmi_call_sequences_keep_the_contract(name, standard, capfd):
    """...and nothing printed on the host's stdout or stderr by any of the calls."""
    machine = machine_for(name, standard)
    machine.TestCase.settings = settings(
        max_examples=EXAMPLES, stateful_step_count=STEPS, deadline=None, derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    machine.TestCase().runTest()
    printed = capfd.readouterr()
    assert printed.out == "" and printed.err == "", printed
    counts = COUNTS[f"{name} {standard}"]
    total = sum(counts.values())
    print(f"\n{name} ({standard}): {total} FMI calls checked: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    # the machine explored the contract: steps taken and refused, sets refused
    assert counts.get("doStep ok", 0) > 0 and counts.get("doStep refused", 0) > 0
    assert counts.get("set_real refused", 0) > 0
    if standard == "fmi3":
        assert counts.get("enterEventMode refused", 0) > 0
    # and read every type of output it has, in step mode too
    for kind, vrs in outputs_of(name, standard).items():
        if vrs:
            assert counts.get(f"get{kind} ok", 0) > 0, kind
