"""Property-based tests of the FMI contract (hypothesis): random sequences of FMI calls with
random values, non-finite and extreme ones included, on every project FMU, against a model
of the FMI 2.0 co-simulation state machine.

Two instances run side by side: the subject gets every call, the shadow only the calls the
subject accepted. The properties:
- no crash, no hang, no fmi2Fatal: every status is fmi2OK or fmi2Error;
- a call the standard does not allow in the current state (or at another communication
  point, or with a non-finite value) is fmi2Error;
- after any refused call the subject gives the same results as the shadow, which never
  received it, to the bit.
"""

from __future__ import annotations

import itertools
import math

import pytest
from fmi_contract import CASES, ERROR, NAMES, OK, Instance
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
)

pytestmark = pytest.mark.usefixtures("fmu_bridge")  # every test on both bridges

INSTANTIATED, INITIALIZATION, STEP, TERMINATED = range(4)
EXAMPLES = 50  # per FMU; each runs up to STEPS calls on two instances
STEPS = 30
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 1e-3, 100.0, 1e308, -1e308, 5e-324, math.nan,
           math.inf, -math.inf]
INTEGERS = [-2**31, -1, 0, 1, 2, 3, 4, 2**31 - 1]
COUNTS: dict[str, dict[str, int]] = {}  # name -> outcome -> calls (reported at the end)
_names = itertools.count()


def machine_for(name: str) -> type[RuleBasedStateMachine]:
    case = CASES[name]

    class FmiCalls(RuleBasedStateMachine):
        def __init__(self):
            super().__init__()
            k = next(_names)
            self.subject = Instance(name, f"{name}-subject-{k}")
            self.shadow = Instance(name, f"{name}-shadow-{k}")
            md = self.subject.description
            self.variables = [v for v in md.modelVariables]
            self.mode, self.time = INSTANTIATED, 0.0
            self.states: list[tuple] = []  # (subject's, shadow's, mode, time)
            self.counts = COUNTS.setdefault(name, {})

        def teardown(self):
            for subject_state, shadow_state, *_ in self.states:
                self.subject.slave.freeFMUstate(subject_state)
                self.shadow.slave.freeFMUstate(shadow_state)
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

        # ---- the rules -----------------------------------------------------------------
        @initialize(in_step_mode=st.booleans())
        def begin(self, in_step_mode):
            """Half the sequences start in step mode: random calls rarely get there."""
            if in_step_mode:
                self.initialize_in_order()

        @precondition(lambda self: self.mode == INSTANTIATED)
        @rule()
        def initialize_in_order(self):
            """setupExperiment, enter and exit, as a host does."""
            if not self.both("setupExperiment", "setupExperiment", None, 0.0, None,
                             must_fail=False):
                return
            self.time = 0.0
            self.both("enter", "enterInitializationMode", must_fail=False)
            self.mode = INITIALIZATION
            if self.both("exit", "exitInitializationMode", must_fail=False):
                self.mode = STEP

        @rule(start=st.sampled_from([0.0, 0.0, 3.0, math.nan, math.inf]),
              stop=st.sampled_from([None, 1e3, -1.0]))
        def setup_experiment(self, start, stop):
            bad = (self.mode != INSTANTIATED or not math.isfinite(start)
                   or (stop is not None and stop < start))
            if self.both("setupExperiment", "setupExperiment", None, start, stop,
                         must_fail=bad):
                self.time = start

        @rule()
        def enter_initialization(self):
            if self.both("enter", "enterInitializationMode",
                         must_fail=self.mode != INSTANTIATED):
                self.mode = INITIALIZATION

        @rule()
        def exit_initialization(self):
            if self.both("exit", "exitInitializationMode",
                         must_fail=self.mode != INITIALIZATION):
                self.mode = STEP

        @rule(data=st.data(), value=st.one_of(st.sampled_from(SPECIAL),
                                              st.floats(-10.0, 10.0)))
        def set_real(self, data, value):
            reals = [v for v in self.variables if v.type == "Real"]
            inputs = [v for v in reals if v.causality == "input"]
            # mostly inputs (in play in every mode), sometimes anything
            v = data.draw(st.sampled_from(inputs or reals) if inputs and data.draw(
                st.booleans()) else st.sampled_from(reals))
            bad = (self.mode == TERMINATED or v.causality == "output"
                   or (v.causality == "parameter" and self.mode >= STEP)
                   or not math.isfinite(value))
            self.both(f"setReal {v.name}={value}", "setReal", [v.valueReference], [value],
                      must_fail=bad)

        @rule(data=st.data(), value=st.sampled_from(INTEGERS))
        def set_integer(self, data, value):
            ints = [v for v in self.variables if v.type == "Integer"]
            if not ints:
                return
            v = data.draw(st.sampled_from(ints))
            bad = (self.mode == TERMINATED or v.causality == "output"
                   or (v.causality == "parameter" and self.mode >= STEP))
            self.both(f"setInteger {v.name}={value}", "setInteger", [v.valueReference],
                      [value], must_fail=bad)

        @rule(data=st.data(), value=st.booleans())
        def set_boolean(self, data, value):
            bools = [v for v in self.variables if v.type == "Boolean"]
            if not bools:
                return
            v = data.draw(st.sampled_from(bools))
            bad = self.mode == TERMINATED or v.causality == "output"
            self.both(f"setBoolean {v.name}={value}", "setBoolean", [v.valueReference],
                      [value], must_fail=bad)

        @rule(when=st.sampled_from(["now", "now", "now", "ahead", "behind", "nan"]),
              factor=st.sampled_from([1.0, 1.0, 0.5, 2.0, 0.0, -1.0, math.nan, math.inf,
                                      1e308]))
        def do_step(self, when, factor):
            h = case.step * factor if math.isfinite(factor) else factor
            t = {"now": self.time, "ahead": self.time + case.step,
                 "behind": self.time - case.step, "nan": math.nan}[when]
            # another communication point, beyond roundoff (1e-6 relative, wider than the
            # FMUs' own 1e-9: in between either answer is right)
            wrong_time = not abs(t - self.time) <= 1e-6 * max(1.0, abs(self.time))
            bad = self.mode != STEP or wrong_time or not (math.isfinite(h) and h > 0)
            if self.both(f"doStep({t}, {h})", "doStep", t, h, must_fail=bad):
                self.time = t + h

        @precondition(lambda self: self.mode == STEP)
        @rule(factor=st.sampled_from([1.0, 0.5]), steps=st.integers(1, 5))
        def step_on(self, factor, steps):
            """Correct steps (most of a host's calls): the sequences get somewhere."""
            for _ in range(steps):
                h = case.step * factor
                if not self.both("doStep", "doStep", self.time, h, must_fail=False):
                    break
                self.time += h

        @rule()
        def terminate(self):
            if self.both("terminate", "terminate", must_fail=self.mode != STEP):
                self.mode = TERMINATED

        @rule()
        def reset(self):
            self.both("reset", "reset", must_fail=False)
            self.mode, self.time = INSTANTIATED, 0.0

        @precondition(lambda self: len(self.states) < 4)
        @rule()
        def get_state(self):
            subject_state = self.subject.slave.getFMUstate()
            shadow_state = self.shadow.slave.getFMUstate()
            self.count("getFMUstate ok")
            self.states.append((subject_state, shadow_state, self.mode, self.time))

        @precondition(lambda self: self.states)
        @rule(data=st.data())
        def set_state(self, data):
            subject_state, shadow_state, mode, time = data.draw(st.sampled_from(self.states))
            self.subject.slave.setFMUstate(subject_state)
            self.shadow.slave.setFMUstate(shadow_state)
            self.count("setFMUstate ok")
            self.mode, self.time = mode, time

        @precondition(lambda self: self.states)
        @rule(data=st.data())
        def free_state(self, data):
            index = data.draw(st.integers(0, len(self.states) - 1))
            subject_state, shadow_state, *_ = self.states.pop(index)
            self.subject.slave.freeFMUstate(subject_state)
            self.shadow.slave.freeFMUstate(shadow_state)
            self.count("freeFMUstate ok")

        # ---- what must hold after every call -------------------------------------------
        @invariant()
        def same_as_the_shadow(self):
            subject, shadow = self.subject.real_outputs(), self.shadow.real_outputs()
            if self.mode == INSTANTIATED:
                assert subject[0] == shadow[0] == ERROR, "getReal before initialisation"
                return
            assert subject[0] == shadow[0], (subject, shadow)
            if subject[0] == OK:
                assert [x.hex() for x in subject[1]] == [x.hex() for x in shadow[1]]

    FmiCalls.__name__ = f"FmiCalls{name}"
    return FmiCalls


@pytest.mark.parametrize("name", NAMES)
def test_random_fmi_call_sequences_keep_the_contract(name):
    machine = machine_for(name)
    machine.TestCase.settings = settings(
        max_examples=EXAMPLES, stateful_step_count=STEPS, deadline=None, derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    machine.TestCase().runTest()
    counts = COUNTS[name]
    total = sum(counts.values())
    print(f"\n{name}: {total} FMI calls checked: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    # the machine explored the contract: steps taken and refused, sets refused
    assert counts.get("doStep ok", 0) > 0 and counts.get("doStep refused", 0) > 0
    assert counts.get("setReal refused", 0) > 0
