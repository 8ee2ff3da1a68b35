"""Crasher FMU, written for the studies' tests: y = value t, taking `step_delay` s of wall
time per step. For one parameter value it kills its process with a segfault half-way
through the run (native code going wrong, as a worker would see it); for another its
doStep fails with fmi2Error and a message (an FMU error); for a third its doStep raises
a TypeError (a bug in the FMU's Python, which the slave base logs as such). Each crash is
first noted in the file named by $COSIM_CRASHER_LOG, if set, so a test can count how often
it was run.
"""

from __future__ import annotations

import ctypes
import os
import time

from cosim.fmi.slave import CosimSlave, Integer, finite, non_negative


class CrasherCore:
    def __init__(self, value: float):
        self.value, self.time = value, 0.0


class Crasher(CosimSlave):
    author = "cosim tests"
    description = "y = value t; segfaults for value == crash_value, fails for fail_value"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.value, self.crash_value, self.fail_value, self.bug_value = 0.0, -1.0, -2.0, -3.0
        self.step_delay, self.crash_time = 0.0, 0.5
        for name, unit, check in (("value", None, finite), ("crash_value", None, finite),
                                  ("fail_value", None, finite), ("bug_value", None, finite),
                                  ("step_delay", "s", non_negative),
                                  ("crash_time", "s", non_negative)):
            self.parameter(name, self, name, unit, name, check)
        self.output("y", lambda: self._core().value * self._core().time, None, "value t")
        # an Integer the 32 bits cannot hold once value is beyond them
        self.output("whole", lambda: int(self._core().value), None, "value, truncated",
                    kind=Integer)

    def build_core(self):
        return CrasherCore(self.value)

    def advance(self, current_time, step_size):
        time.sleep(self.step_delay)
        core = self.core
        if current_time >= self.crash_time and self.value == self.crash_value:
            if log := os.environ.get("COSIM_CRASHER_LOG"):
                with open(log, "a") as f:
                    f.write(f"crash value={self.value} pid={os.getpid()}\n")
            ctypes.string_at(0)  # a segfault: the process dies, no exception
        if current_time >= self.crash_time and self.value == self.fail_value:
            raise ValueError(f"diverged at t = {current_time:g} s (value {self.value:g})")
        if current_time >= self.crash_time and self.value == self.bug_value:
            raise TypeError(f"a bug at t = {current_time:g} s")
        core.time = current_time + step_size
