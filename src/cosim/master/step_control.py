"""How a run advances: fixed macro steps, or a step the coupling error controls.

**Fixed steps** (`step_control = "none"`): t_k = start + k H. A step that holds an
announced event off its FMU's own step grid (below; an insertion, not the APE's samples,
which the multi-rate plan lands on) is split there and at every announced event inside
it: [t_k, e1], [e1, e2], ..., every instance taking every piece (an instance with
substeps takes them in each piece, so its steps there are shorter). The recorded grid
stays t_k.

**Step control** (`"richardson"`, `"indicator"`): the instances with a fixed sample period
(`sample_periods`, a scenario's StepSizeHint) keep it: each is stepped once per sample,
at t = start + k T (k an integer count, never an accumulated time), with its inputs at
that instant; its outputs are read at its sample instants only, all of those due at one
instant before any of them steps. A fixed-period part that feeds nothing into the
adaptive part trails it: its samples do not cut the adaptive steps, and after each
accepted step it takes those the step covered, reading the adaptive part's outputs along
their lines through the last two points (trailing_interpolation "quadratic": the
parabolas through the last three). Every other instance is in the adaptive
part, stepped together by one communication step h:
- `richardson` (step doubling): from saved FMU states, one step of h, then (restored) two
  of h / 2; err = weighted RMS over the connected Real outputs of the adaptive part of
  (full - halves) / (2^p - 1) with atol, rtol (estimate.weighted_rms), p the coupling's
  order (zoh 1, linear 2). err <= 1: accepted, continuing from the two half steps (the
  more accurate); else the states are restored and h shrinks (estimate.next_step). At
  hmin the step is accepted whatever err (counted, one warning): never an endless loop.
- `indicator` (no rollback): one step; its indicator (the sources' new values against
  the rule's prediction) gives err and the next h; nothing is retried.
With iterative coupling each of those steps is an iterated step of the adaptive part.
The weights' rtol is relative to the values, or (error_scale "range") also to the range
each source has produced so far. error_outputs "all" adds the adaptive part's unconnected
Real outputs to the norm (each with its own history and range). At a fixed-period
instance's sample instant (its outputs jump) the step restarts at the step proposed after
the previous sample's first step.

The FMU calls of the steps and samples run in C where the master has its executor
(executor.NativeParts: one call per adaptive step, one per batch of trailing samples),
in the Python loop otherwise; the two give the same bits (tests). The step rule, the
landings and the rejections are here either way.

A communication step never passes, and lands exactly on (the step ends at the value
itself, no accumulated float): the stop time, the output instants start + j interval, the
fixed-period instances' sample instants, and the announced events. A landing closer than
hmin beyond t + h is taken in this step rather than leaving a sliver. After landing on an
event the step restarts at the first step (`macro_step`).

**Known events** (an FMI 2.0 convention; hosts that ignore it see one more output): an
FMU that knows its next event has a Real output `next_event_time` (s). After
initialisation and after every doStep it holds the time of its next event strictly after
its current time, 1e300 when none is ahead. The master reads it then.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from typing import TYPE_CHECKING

import numpy as np

from cosim.master.estimate import next_step, weighted_rms, weighted_squares
from cosim.master.instance import NEXT_EVENT

if TYPE_CHECKING:
    from cosim.master.executor import NativeParts
    from cosim.master.master import Master

NONE_AHEAD = 1e300
SAME_TIME = 1e-12  # s (relative beyond 1 s): marks this close are one instant


def same_time(a: float, b: float) -> bool:
    """Two marks at one instant: k T and j interval may differ by a rounding."""
    return abs(a - b) <= SAME_TIME * max(1.0, abs(a))


def event_getters(master: Master) -> dict[str, object]:
    """Per instance announcing events: a function returning its next event's time."""
    out = {}
    for name, inst in master.system.instances.items():
        v = inst.variables.get(NEXT_EVENT)
        if v is not None and v.causality == "output" and v.type == "Real":
            get = inst.calls.getter("Real", [v.valueReference])
            out[name] = (lambda g=get: g()[0])
    return out


def refusals(master: Master) -> list[str]:
    """Why this system cannot run under its step control (one line), or nothing."""
    s = master.settings
    if s.step_control == "none":
        return []
    if any(n != 1 for n in s.substeps.values()):
        return [f"step control '{s.step_control}' keeps instances at their own rate by "
                "sample_periods, not substeps"]
    needs = [("canHandleVariableCommunicationStepSize", "take variable steps")]
    if s.step_control == "richardson":
        needs.insert(0, ("canGetAndSetFMUstate", "roll back"))
    out = []
    for name, inst in master.system.instances.items():
        if name in s.sample_periods:
            continue
        cs = inst.description.coSimulation
        missing = [what for flag, what in needs if not getattr(cs, flag)]
        if missing:
            out.append(f"step control '{s.step_control}': {name} ({inst.path.name}) cannot "
                       f"{' or '.join(missing)} "
                       f"({', '.join(f for f, w in needs if w in missing)} false)")
    return out


class FixedSteps:
    """t_k = start + k H, recorded every `every` steps and at the stop time; steps split
    at announced events."""

    def __init__(self, master: Master, start: float, stop: float, interval: float | None):
        self.m, self.start = master, start
        self.steps, self.every = master.check_run(stop, [], interval, start)
        self.k = 0
        self.events = event_getters(master)
        self.landed: list[float] = []

    def done(self, t: float) -> bool:
        return self.k == self.steps

    def advance(self, t: float) -> tuple[float, bool]:
        m, H = self.m, self.m.settings.macro_step
        self.k += 1
        t_end = self.start + self.k * H
        segment = t
        # Only a step holding an event off its FMU's own grid (an insertion) is split, and
        # then at every announced event in it (the APE's samples too), so that each
        # sub-stepped instance still lands on its samples in the pieces.
        split = self.events and self.inside(self.next_off_grid_event(), segment, t_end)
        while split:
            e = min(get() for get in self.events.values())
            if not self.inside(e, segment, t_end):
                break
            m.advance_fixed(segment, e - segment)
            self.landed.append(e)
            segment = e
        # the whole step H as it is unless cut (t_end - t need not equal H to the bit)
        m.advance_fixed(segment, H if segment == t else t_end - segment)
        return t_end, self.k % self.every == 0 or self.k == self.steps

    @staticmethod
    def inside(e: float | None, a: float, b: float) -> bool:
        """e strictly inside (a, b), "the same instant" relative: at t = 1e4 s two
        roundings of one instant differ by 2e-12 s, and a step that short would wreck the
        linear extrapolation's slope."""
        return e is not None and a < e < b and not same_time(e, a) and not same_time(e, b)

    def next_off_grid_event(self) -> float | None:
        """The earliest announced event that is not already a communication point of the
        instance announcing it: an event on its own step grid (the APE's samples at its
        sub-step) is landed on by the multi-rate plan, and splitting every instance's
        step there would only make the whole system step at the fastest rate."""
        s, out = self.m.settings, None
        for name, get in self.events.items():
            e = get()
            h = s.macro_step / s.substeps.get(name, 1)
            k = round((e - self.start) / h)
            if same_time(e, self.start + k * h):
                continue
            out = e if out is None else min(out, e)
        return out

    def metadata(self) -> dict:
        return {"events_landed": self.landed} if self.events else {}


class Controlled:
    """A run whose communication step the coupling error controls (module docstring)."""

    def __init__(self, master: Master, start: float, stop: float, interval: float | None):
        m, s = master, master.settings
        self.m, self.s, self.start, self.stop, self.interval = m, s, start, stop, interval
        if interval is not None and not (math.isfinite(interval) and interval > 0):
            raise ValueError(f"the output interval {interval} s must be > 0")
        self.h = s.macro_step
        self.hmin = s.hmin if s.hmin is not None else s.macro_step / 1000
        self.hmax = s.hmax if s.hmax is not None else stop - start
        self.fixed = {n: s.sample_periods[n] for n in m.system.order if n in s.sample_periods}
        # instances of one period are due together: one sample count per period
        self.groups: dict[float, tuple[str, ...]] = {}
        for n, period in self.fixed.items():
            self.groups[period] = (*self.groups.get(period, ()), n)
        self.ticks = dict.fromkeys(self.groups, 0)
        self.adaptive = [n for n in m.system.order if n not in self.fixed]
        self.adaptive_set = set(self.adaptive)
        # A fixed-period part that feeds nothing into the adaptive part (the mission's
        # pointing loops, fed by the attitude alone) trails it: its sample instants do not
        # cut the adaptive steps; after each accepted step it takes the samples that step
        # covered, its inputs interpolated along the adaptive outputs' last line.
        self.trailing = bool(self.fixed) and bool(self.adaptive) and not any(
            c.source in self.fixed and c.target in self.adaptive_set for c in m.connections)
        self.own = [i for i, c in enumerate(m.connections) if c.source in self.adaptive_set]
        # trailing_interpolation "quadratic": the trailing part reads the adaptive part's
        # lines as the parabola through their last three points (_bend)
        self.quadratic = self.trailing and s.trailing_interpolation == "quadratic"
        self.bent = np.array([i for i in self.own if m._rule_order[i]], int)
        self.t_before: float | None = None  # the start of the last accepted step
        self.middle: tuple[float, np.ndarray] | None = None  # step doubling's half way
        self.real = np.array([i for i in self.own if m.system.instances[
            m.connections[i].source].variable(m.connections[i].output).type == "Real"], int)
        self.extra = self._extra_outputs() if s.error_outputs == "all" else []
        self.p = 1 if s.extrapolation == "zoh" else 2  # the coupling's order
        # the order in h of what err measures (estimate.py)
        self.q = self.p + 1 if s.step_control == "richardson" else self.p
        self.outputs_done = 0
        # the step proposed after the first step from a sample instant: the next sample
        # starts with it (a fixed-period output jumps there; h grown since would be
        # rejected down to it again, several times per sample)
        self.after_sample: float | None = None
        # a trailing instance's events are its samples (the APE's), taken as they come: not
        # marks, and not read
        self.events = {n: get for n, get in event_getters(m).items()
                       if not (self.trailing and n in self.fixed)}
        self.next_events = {n: get() for n, get in self.events.items()}
        self.x_value = self.x_slope = self.x_when = None
        if self.extra:
            self.x_low = self.x_high = self._read_extra()
            self._commit_extra(self.x_low, start)
        self.accepted = self.rejected = self.at_hmin = 0
        self.smallest, self.largest = math.inf, 0.0
        self.landed: list[float] = []
        self.trace: list[tuple[float, float, float, bool]] = []  # (t, h, err, accepted)
        # the FMU calls in C (executor.py) where the master has its executor; the step
        # rule, landings and rejections here either way
        self.native: NativeParts | None = None if m.executor is None else m.executor.parts(
            self.adaptive, self.own, self.fixed)
        self.keeper = m if m.executor is None else m.executor  # the history's
        self.norm = tuple(self.real.tolist())  # the indicator's norm, in C: NORM's batch
        if self.native is not None:
            self.native.weights(s.atol, s.rtol, s.error_scale == "range")
        n = len(m.connections)
        self.bend, self.pivot = ((m.executor.bend, m.executor.pivot) if m.executor
                                 else (np.zeros(n), np.zeros(n)))

    def done(self, t: float) -> bool:
        return t >= self.stop

    # ---- the unconnected outputs in the norm (error_outputs "all") -----------------------
    def _extra_outputs(self) -> list:
        """Getters of the adaptive part's Real outputs that no connection carries."""
        m = self.m
        connected = {(c.source, c.output) for c in m.connections}
        out = []
        for name in self.adaptive:
            inst = m.system.instances[name]
            refs = [v.valueReference for v in inst.variables.values()
                    if v.causality == "output" and v.type == "Real" and v.name != NEXT_EVENT
                    and (name, v.name) not in connected]
            if refs:
                out.append(inst.calls.getter("Real", refs))
        return out

    def _read_extra(self) -> np.ndarray:
        return np.array([v for get in self.extra for v in get()], float)

    def _commit_extra(self, values: np.ndarray, t: float) -> None:
        """The unconnected outputs' own history (what the indicator keeps for the
        connected ones): value, slope, time, range."""
        if self.x_when is not None and t > self.x_when:
            self.x_slope = (values - self.x_value) / (t - self.x_when)
        else:
            self.x_slope = np.zeros_like(values)
        self.x_value, self.x_when = values, t
        self.x_low, self.x_high = np.minimum(self.x_low, values), np.maximum(self.x_high,
                                                                              values)

    # ---- where the step may end -----------------------------------------------------------
    def sample_time(self, period: float, k: int) -> float:
        return self.start + k * period

    def output_time(self, j: int) -> float:
        return self.start + j * self.interval

    def _landing(self, t: float) -> tuple[float, str | None]:
        """The end of the next step, and what it lands on (None: the controller's h)."""
        h = min(max(self.h, self.hmin), self.hmax)
        marks = [(self.stop, "stop")]
        if not self.trailing:
            marks += [(self.sample_time(T, k), "sample") for T, k in self.ticks.items()]
        if self.interval is not None:
            marks.append((self.output_time(self.outputs_done + 1), "output"))
        marks += [(e, "event") for e in self.next_events.values()]
        mark, kind = min((m, k) for m, k in marks if m > t and not same_time(m, t))
        if mark <= t + h + self.hmin:
            return mark, kind
        return t + h, None

    # ---- one step ------------------------------------------------------------------------
    def advance(self, t: float) -> tuple[float, bool]:
        sampled = not self.trailing and self._fixed_due(t)
        if sampled and self.after_sample is not None:
            self.h = self.after_sample
        t_next, kind = self._landing(t)
        extra = None  # the unconnected outputs' new values, if read already
        if self.s.step_control == "richardson":
            landing = t_next
            t_next, err = self._doubling(t, t_next)
            if t_next != landing:  # shrunk after a rejection: lands on nothing
                kind = None
        else:
            before = self._slopes() if self.quadratic and self.t_before is not None else None
            err, extra = self._indicated(t, t_next)
            self.trace.append((t, t_next - t, err, True))
        if self.extra:
            self._commit_extra(self._read_extra() if extra is None else extra, t_next)
        h = t_next - t
        self.accepted += 1
        self.smallest, self.largest = min(self.smallest, h), max(self.largest, h)
        proposal = next_step(h, err, self.q)
        if kind is not None and err <= 1:  # a step cut to land does not shrink h
            proposal = max(proposal, self.h)
        self.h = min(max(proposal, self.hmin), self.hmax)
        if sampled:
            self.after_sample = self.h
        if self.quadratic:  # through the points at t_before, t, t_next; or half way
            if self.s.step_control == "richardson":
                self._bend(self.middle[1], t, self.middle[0], t_next)
            else:
                self._bend(before, self.t_before, t, t_next)
            self.t_before = None if kind == "event" else t  # no parabola across a jump
        row = self.interval is None or same_time(t_next, self.stop)
        while self.interval is not None and (
                self.output_time(self.outputs_done + 1) < t_next
                or same_time(self.output_time(self.outputs_done + 1), t_next)):
            self.outputs_done += 1
            row = True
        # the trailing samples, then before a row their inputs at their time (in C, one
        # call for both)
        if self.trailing and not self._fixed_behind(t_next, row) and row:
            self._trailing_now()
        self.next_events = {n: get() for n, get in self.events.items()}
        if same_time(t_next, self.stop):
            t_next = self.stop
        if kind == "event":
            self.landed.append(t_next)
            self.h = self.s.macro_step  # restart small
        return t_next, row

    def _indicated(self, t: float, t_next: float) -> tuple[float, np.ndarray | None]:
        """The indicator's step: one step to t_next, committed; err = the weighted RMS
        of (new value - the rule's prediction) over the connected Real outputs (in C:
        NORM, before the commit), then (error_outputs "all") the unconnected ones, summed
        in that order (estimate.weighted_squares). Also the unconnected outputs' values."""
        s = self.s
        if self.native is not None:
            for name in self.adaptive:
                self.m.calls[name]["doStep"] += 1
            total = self.native.step_norm(t, t_next, self.norm)
        else:
            predicted = self._predicted(t_next).tolist()
            new = np.asarray(self._step(t, t_next, commit=True))[self.real].tolist()
            span = None
            if s.error_scale == "range":  # with the new values (C: NORM's high, low)
                ind = self.m.indicator
                span = (ind.high[self.real] - ind.low[self.real]).tolist()
            total = weighted_squares(new, predicted, s.atol, s.rtol, span)
        count, extra = len(self.norm), None
        if self.extra:  # their own history and range (before the new values)
            order = 0.0 if s.extrapolation == "zoh" else 1.0
            extra = self._read_extra()
            predicted = self.x_value + order * self.x_slope * (t_next - self.x_when)
            span = (self.x_high - self.x_low).tolist() if s.error_scale == "range" else None
            total = weighted_squares(extra.tolist(), predicted.tolist(), s.atol, s.rtol,
                                     span, total)
            count += len(extra)
        return (math.sqrt(total / count) if count else 0.0), extra

    def _err(self, a: np.ndarray, b: np.ndarray) -> float:
        """The weighted RMS over the connected Real outputs, then (error_outputs "all")
        the unconnected ones."""
        span = None
        if self.s.error_scale == "range":  # the sources' range so far (the indicator's)
            ind = self.m.indicator
            span = np.maximum(ind.high[self.real] - ind.low[self.real], 0.0)
            if self.extra:
                span = np.concatenate([span, np.maximum(self.x_high - self.x_low, 0.0)])
        return weighted_rms(a, b, self.s.atol, self.s.rtol, span)

    def _with_extra(self, values: list) -> np.ndarray:
        out = np.asarray(values)[self.real]
        return np.concatenate([out, self._read_extra()]) if self.extra else out

    def _fixed_due(self, t: float) -> bool:
        """Step the fixed-period instances whose sample instant is t, once each; whether
        any was."""
        due = self._due(t)
        if due:
            self._take([(t, due)])
        return bool(due)

    def _due(self, t: float) -> tuple[str, ...]:
        """The fixed-period instances whose sample instant is t (in the system's order),
        their sample counted."""
        periods = [T for T, k in self.ticks.items() if same_time(t, self.sample_time(T, k))]
        for T in periods:
            self.ticks[T] += 1
        if len(periods) == 1:
            return self.groups[periods[0]]
        return tuple(n for n in self.fixed if self.fixed[n] in periods)

    def _trailing_now(self) -> None:
        """Before a row: each trailing group's direct-feedthrough inputs set to their
        values at the group's own time (the end of its last sample), so that what is
        recorded of its outputs follows from its inputs at that time. Its last step had
        set them to that step's midpoint values: the mission's sensors recorded their
        pointing error with the attitude T / 2 old. Setting inputs changes no state: the
        next sample sets them again, the same values."""
        m = self.m
        for T, k in self.ticks.items():
            at, group = self.sample_time(T, k), self.groups[T]
            if self.native is not None:
                self.native.propagate_at(group, at, self.quadratic)
            else:
                m.propagate(self._trail_at(at), set(group))

    def _fixed_behind(self, t_end: float, now: bool = False) -> bool:
        """A trailing fixed-period part: the samples whose steps end by t_end (at the stop
        time: every sample before it), in time order. now: then _trailing_now's
        propagation, where the whole loop runs in C; whether it was done."""
        last = same_time(t_end, self.stop)
        if self.native is not None and len(self.ticks) == 1:  # the whole loop in C
            ((T, k),) = self.ticks.items()
            self.ticks[T] = self.native.trailing(self.groups[T], self.start, T, t_end, last,
                                                 k, self.quadratic, now)
            for name in self.groups[T]:
                self.m.calls[name]["doStep"] += self.ticks[T] - k
            return now
        items = []
        while True:
            s, T = min((self.sample_time(T, k), T) for T, k in self.ticks.items())
            end = s + T
            if not (end < t_end or same_time(end, t_end)
                    or (last and s < t_end and not same_time(s, t_end))):
                break
            items.append((s, self._due(s)))
        if items:
            self._take(items)
        return False

    def _take(self, items: list[tuple[float, tuple[str, ...]]]) -> None:
        """The samples (instant, the instances due), in order. At each, Jacobi among the
        due instances: all their outputs at t are read (made consistent along their
        direct feedthrough, the other sources by the rule at t) before any steps, so none
        sees another's output a sample late (the APM and the boom, a stiff pair, diverged
        so). In C, the whole batch in one call."""
        m = self.m
        if self.native is not None:
            self.native.samples(items, self.quadratic)
            for due, count in Counter(due for _, due in items).items():
                for name in due:
                    m.calls[name]["doStep"] += count
        else:
            for t, due in items:
                at_t = m.propagate(self._trail_at(t), due)
                idx = [i for i, c in enumerate(m.connections) if c.source in due]
                m._sample(idx, [at_t[i] for i in idx], t)
                for name in due:
                    self._write_inputs(name, t + 0.5 * self.fixed[name], None, set(),
                                       self.quadratic)
                    m.do_step(name, m.system.instances[name].calls.do_step, t,
                              self.fixed[name])
        for name in {n for _, due in items for n in due} & self.events.keys():
            self.next_events[name] = self.events[name]()

    def _write_inputs(self, name: str, t_mid: float, fresh: list | None, stepped: set,
                      bent: bool = False) -> None:
        """An instance's inputs for a step whose midpoint is t_mid, by the master's rules
        (bent: each line plus its bend, executor.c's INTERPOLATE)."""
        m = self.m
        current, slope, when, order = m._current, m._slope, m._when, m._rule_order
        linear = self.s.extrapolation == "linear"
        bend, pivot = (self.bend.tolist(), self.pivot.tolist()) if bent else ((), ())
        for writer in m.ports[name].writers:
            values = []
            for i in writer.idx:
                if fresh is not None and not m.discrete[i] and \
                        m.connections[i].source in stepped:
                    values.append(current[i] + (fresh[i] - current[i]) * 0.5 if linear
                                  else fresh[i])
                elif bent and order[i]:
                    values.append(current[i] + order[i] * slope[i] * (t_mid - when[i])
                                  + bend[i] * (t_mid - when[i]) * (t_mid - pivot[i]))
                else:
                    values.append(current[i] + order[i] * slope[i] * (t_mid - when[i]))
            writer.write(values)

    def _predicted(self, t: float) -> np.ndarray:
        """What the rules predict for the adaptive part's Real outputs at t."""
        if self.native is not None:  # the same arithmetic on the executor's arrays
            x, r = self.m.executor, self.real
            return x.current[r] + x.rule_order[r] * x.slope[r] * (t - x.when[r])
        return np.array(self._rules_at(t))[self.real]

    def _rules_at(self, t: float) -> list[float]:
        """Every connection's value at t by its rule, from the master's history (the Python
        loop's; executor.c's PREDICT is the same arithmetic)."""
        m = self.m
        return [c + o * k * (t - w) for c, o, k, w in zip(
            m._current, m._rule_order, m._slope, m._when, strict=True)]

    def _trail_at(self, t: float) -> list[float]:
        """What a trailing part reads at t: the rules, plus (quadratic) each line's bend
        (executor.c's PREDICT_BENT, the same arithmetic)."""
        if not self.quadratic:
            return self._rules_at(t)
        m = self.m
        return [c + o * k * (t - w) + b * (t - w) * (t - p) for c, o, k, w, b, p in zip(
            m._current, m._rule_order, m._slope, m._when, self.bend.tolist(),
            self.pivot.tolist(), strict=False)]

    def _slopes(self) -> np.ndarray:
        """The adaptive part's lines' slopes now (a copy)."""
        return np.asarray(self.keeper.slope if self.native is not None
                          else self.m._slope)[self.bent]

    def _bend(self, before: np.ndarray | None, t_first: float | None, middle: float,
              t_end: float) -> None:
        """The trailing part's parabola through each adaptive line's points at t_first,
        middle and t_end (their values at middle and t_end are the history's, `before` the
        slope over t_first .. middle): bend = the second divided difference, pivot =
        middle, so that the value at s is current + slope (s - t_end) + bend (s - t_end)
        (s - middle). Without a first point (the run's first step, the step after an
        event) the bend is 0: the line."""
        if before is None:
            self.bend[self.bent] = 0.0
        else:
            self.bend[self.bent] = (self._slopes() - before) / (t_end - t_first)
        self.pivot[self.bent] = middle

    def _step(self, t: float, t_end: float, commit: bool) -> list:
        """One communication step of the adaptive part from t to t_end; the coupled values
        at t_end (the fixed-period instances' as they were). commit: into the history."""
        m = self.m
        h = t_end - t
        if self.native is not None:
            for name in self.adaptive:
                m.calls[name]["doStep"] += 1
            return self.native.step(t, t_end, commit)
        if self.s.iterative:
            at_t = np.array(m._current, float)
            before = at_t - np.array(m._slope) * h
            new = m._iterate(t, at_t, before, h, self.adaptive_set).tolist()
        else:
            seidel = self.s.algorithm == "gauss-seidel"
            fresh = m._current[:] if seidel else None
            stepped: set[str] = set()
            instances = m.system.instances
            for name in self.adaptive:
                self._write_inputs(name, t + 0.5 * h, fresh, stepped)
                m.do_step(name, instances[name].calls.do_step, t, h)
                stepped.add(name)
                if fresh is not None:
                    m.ports[name].read(fresh)
            new = m.propagate(m._current[:], self.adaptive_set)
        if commit:
            m._sample(self.own, [new[i] for i in self.own], t_end)
        return new

    def _doubling(self, t: float, t_next: float) -> tuple[float, float]:
        """Step doubling from t towards t_next; the accepted end and its err."""
        m = self.m
        history = self.keeper.history()
        states = {n: m.get_state(n) for n in self.adaptive}
        scale = 2.0 ** self.p - 1.0
        try:
            while True:
                full = self._with_extra(self._step(t, t_next, commit=False))
                self._restore(states, history)
                middle = t + 0.5 * (t_next - t)
                self._step(t, middle, commit=True)
                if self.quadratic:
                    self.middle = (middle, self._slopes())
                half = self._with_extra(self._step(middle, t_next, commit=True))
                err = self._err(full, half) / scale
                h = t_next - t
                self.trace.append((t, h, err, err <= 1.0 or h <= self.hmin * (1 + 1e-12)))
                if err <= 1.0:
                    return t_next, err
                if h <= self.hmin * (1 + 1e-12):
                    self.at_hmin += 1
                    if self.at_hmin == 1:
                        warnings.warn(f"step control: a step at hmin = {self.hmin:g} s "
                                      f"(t = {t:g} s) was accepted with error {err:.3g} "
                                      "times the tolerance", RuntimeWarning, stacklevel=2)
                    return t_next, err
                self.rejected += 1
                self._restore(states, history)
                t_next = t + max(self.hmin, next_step(h, err, self.q))
        finally:
            m.system.free_states(states)

    def _restore(self, states: dict, history) -> None:
        for n, state in states.items():
            self.m.set_state(n, state)
        self.keeper.restore_history(history)
        if self.native is not None:
            self.m.executor.forget()  # the FMUs' inputs are the saved ones

    def metadata(self) -> dict:
        return {"step_control": {
            "accepted_steps": self.accepted, "rejected_steps": self.rejected,
            "accepted_at_hmin": self.at_hmin,
            "smallest_step": self.smallest if self.accepted else None,
            "largest_step": self.largest if self.accepted else None,
            "hmin": self.hmin, "hmax": self.hmax, "calls": self.m.calls,
            "events_landed": self.landed}}
