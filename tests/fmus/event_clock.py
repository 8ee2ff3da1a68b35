"""EventClock FMU, written for the master's step-control tests: it announces its events
by the `next_event_time` convention (docs/master.md) and counts how the master met them.

    y' = u, and y jumps by `jump` at each event t_k = offset + k period (k = 0 .. count-1)

After every doStep, `hits` counts the events a step ended on (to 1e-12 s), `crossed` those
a step passed over, `steps` the doSteps taken. `next_event_time` is the next t_k strictly
after the current time, 1e300 when none is ahead. Event times come from the integer k,
never an accumulated time.
"""

from __future__ import annotations

import math

from pythonfmu import Integer

from cosim.fmi.slave import CosimSlave, finite, non_negative, positive

LANDED = 1e-12  # s: a step ending this close to an event ended on it
NONE_AHEAD = 1e300


class ClockCore:
    def __init__(self, offset: float, period: float, count: int, jump: float):
        self.offset, self.period, self.count, self.jump = offset, period, count, jump
        self.time, self.y = 0.0, 0.0
        self.hits = self.crossed = self.steps = 0

    def event(self, k: int) -> float:
        return self.offset + k * self.period

    def next_event(self) -> float:
        """The first event strictly after the current time (an event within LANDED of it
        was reached)."""
        k = max(0, math.floor((self.time - self.offset) / self.period))
        while k < self.count and self.event(k) <= self.time + LANDED:
            k += 1
        return self.event(k) if k < self.count else NONE_AHEAD

    def step(self, t: float, h: float, u: float) -> None:
        end = t + h
        self.time = t
        e = self.next_event()
        while e <= end + LANDED:
            if abs(end - e) <= LANDED:
                self.hits += 1
            else:
                self.crossed += 1
            self.y += self.jump
            self.time = e
            e = self.next_event()
        self.y += u * h
        self.time, self.steps = end, self.steps + 1


class EventClock(CosimSlave):
    author = "cosim tests"
    description = "an integrator that jumps at announced events and counts how it met them"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.offset, self.period, self.jump, self.count = 0.05, 0.1, 1.0, 1000
        self.u = 0.0
        for name, unit, check in (("offset", "s", non_negative), ("period", "s", positive),
                                  ("jump", None, finite)):
            self.parameter(name, self, name, unit, name, check)
        self.parameter("count", self, "count", None, "number of events", non_negative,
                       integer=True)
        self.input("u", lambda: self.u, lambda v: setattr(self, "u", v), None, "rate of y")
        self.output("y", lambda: float(self._core().y), None, "integral of u plus the jumps")
        self.output("next_event_time", lambda: float(self._core().next_event()), "s",
                    "time of the next event strictly after the current time; 1e300 when "
                    "none is ahead")
        for name, what in (("hits", "events a step ended on"),
                           ("crossed", "events a step passed over"),
                           ("steps", "doSteps taken")):
            self.output(name, lambda n=name: int(getattr(self._core(), n)), None, what,
                        kind=Integer)

    def build_core(self):
        return ClockCore(self.offset, self.period, int(self.count), self.jump)

    def advance(self, current_time, step_size):
        self.core.step(current_time, step_size, self.u)
