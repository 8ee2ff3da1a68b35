"""Announced events (docs/fmi-contract.md): the `next_event_time` output of the tether and
the APE. The tether announces where its integration stops (the length law's joins and
the particle insertions), and stops exactly there; the APE announces its sample instants
t0 + k T_s, from the integer k, and its output changes only there."""

from __future__ import annotations

import itertools
import math

import fmu_checks
import pytest
from conftest import ORCHESTRATION, fmu_path
from fmpy import read_model_description

from cosim.adcs.pointing_electronics import ApeParameters, PointingElectronics
from cosim.master import FmuInstance
from cosim.tether import Mode, TetherModel, TetherParameters
from cosim.tether.parameters import Integrator

NO_EVENT = 1e300  # the convention's "none ahead"


def law_events(p: TetherParameters) -> list[tuple[float, str]]:
    """The note's length law's events in closed form, written out independently of
    deployment.py: the joins l1, l2 and the insertions at l = n Ls + delta, for
    l1 < Ls + delta < 2 Ls + delta < l2 < 3 Ls + delta < L = l1 + l2 (the defaults)."""
    k, l0, ls, delta = p.alpha * p.orbit_rate, p.initial_length, p.segment_length, (
        p.insertion_offset)
    t1 = math.log(p.l1 / l0) / k
    t2 = t1 + (p.l2 - p.l1) / (k * p.l1)
    final = p.l1 + p.l2
    events = [(t1, "join l1"),
              (t1 + (ls + delta - p.l1) / (k * p.l1), "insertion 2"),
              (t1 + (2 * ls + delta - p.l1) / (k * p.l1), "insertion 3"),
              (t2, "join l2"),
              (t2 - math.log((final - 3 * ls - delta) / (final - p.l2)) / k, "insertion 4")]
    assert [t for t, _ in events] == sorted(t for t, _ in events)
    return events


class InsertionLog:
    """Wraps a model's `_insert_particle`: the model time of every insertion it makes."""

    def __init__(self, model: TetherModel):
        self.times: list[float] = []
        insert = model._insert_particle

        def logged(piece):
            self.times.append(model.time)
            insert(piece)
        model._insert_particle = logged


def step_through_events(model: TetherModel, t_stop: float, h: float) -> list[float]:
    """A master's loop: fixed steps h, cut short at each announced event. Returns the
    announced times it stepped to, each checked strictly after the time it was read."""
    announced = []
    while model.time < t_stop:
        event = model.next_event_time()
        assert event > model.time
        t_next = min(model.time + h, t_stop)
        if event <= t_next:
            t_next = event
            announced.append(event)
        model.advance(t_next)
    return announced


def test_the_tether_announces_every_insertion_and_join_of_the_notes_deployment():
    """Announced = the closed form to 1e-12 relative (measured: identical), and = where
    the model inserts, exactly (one function gives both)."""
    model = TetherModel()
    log = InsertionLog(model)
    announced = step_through_events(model, 11100.0, 10.0)
    expected = law_events(model.params)
    assert announced == pytest.approx([t for t, _ in expected], rel=1e-12)
    insertions = [t for (t, what), a in zip(expected, announced, strict=True)
                  if what.startswith("insertion")]
    assert len(log.times) == len(insertions) == 3
    made = [a for (_, what), a in zip(expected, announced, strict=True)
            if what.startswith("insertion")]
    assert log.times == made  # to the bit: 0 s, well inside 1e-12 s
    assert model.n == model.params.n_segments
    assert model.next_event_time() == math.inf  # fully deployed, the law's last piece


def test_stepping_over_the_announced_times_inserts_at_the_same_instants():
    """A fixed 10 s grid that ignores the announcement: the insertions are made at the
    announced instants all the same (inside the steps)."""
    announcer, ignorer = TetherModel(), TetherModel()
    log_a, log_i = InsertionLog(announcer), InsertionLog(ignorer)
    step_through_events(announcer, 11100.0, 10.0)
    for t in range(10, 11101, 10):
        ignorer.advance(float(t))
    assert log_i.times == log_a.times and len(log_a.times) == 3


def test_the_law_stopped_at_l_announces_its_last_join():
    """l1 > L - l2: the law would overshoot L and is stopped there: a join at l = L."""
    params = TetherParameters(l1=300.0, l2=760.0, alpha=1.0)
    model = TetherModel(params)
    announced = step_through_events(model, 12000.0, 50.0)
    full = model.pieces[-2].t_end
    assert model.pieces[-1].a == params.tether_length and announced[-1] == full
    assert model.length() == pytest.approx(params.tether_length, abs=1e-9)


def insertion_under(params: TetherParameters, t: float, length: float, n: int,
                    rate: float) -> float:
    """Mode 2, written out independently of deployment.py: when l = n Ls + delta (the
    next insertion) if l' = rate is held from length `length` at t; inf for none."""
    target = n * params.tether_length / params.n_segments + params.insertion_offset
    if n >= params.n_segments or rate <= 0.0:
        return math.inf
    return t + (target - length) / rate


def changing_rate(k: int) -> float:
    """The rate commanded over grid step k (m/s): it changes at every step, by up to 0.8
    m/s, and is 0 every ninth step (no insertion ahead then)."""
    return 0.0 if k % 9 == 4 else 1.0 + 0.6 * math.sin(0.7 * k)


def held_insertions(params: TetherParameters, rates: list[float], h: float) -> list[float]:
    """The insertion instants when rates[k] is held over [k h, (k + 1) h], from the
    length history l((k + 1) h) = l(k h) + rates[k] h alone."""
    out, length, n = [], params.initial_length, 1
    for k, rate in enumerate(rates):
        t_end = (k + 1) * h
        while (event := insertion_under(params, k * h, length, n, rate)) <= t_end:
            out.append(event)
            n += 1
        length += rate * h
    return out


MODE2_H, MODE2_STEPS = 10.0, 90  # 900 s: the three insertions at about 1 m/s


def test_external_rate_announces_the_insertion_of_the_rate_it_is_given():
    """The rate given (by default the command set last) held from now; none for 0 or a
    retrieval; a step to it with that rate inserts at its end, to the bit."""
    params = TetherParameters(mode=Mode.EXTERNAL_RATE)
    model = TetherModel(params)
    log = InsertionLog(model)
    assert model.next_event_time() == math.inf  # the command is 0 until set
    assert model.next_event_time(2.0) == pytest.approx(
        insertion_under(params, 0.0, params.initial_length, 1, 2.0), rel=1e-12)
    model.set_length_rate_command(2.0)
    model.advance(1.0)
    first = model.next_event_time()
    assert first == pytest.approx(insertion_under(params, 1.0, model.length(), 1, 2.0),
                                  rel=1e-12)
    faster = model.next_event_time(4.0)
    assert faster == pytest.approx(insertion_under(params, 1.0, model.length(), 1, 4.0),
                                   rel=1e-12) and faster < first
    assert model.next_event_time(0.0) == model.next_event_time(-0.01) == math.inf
    model.advance(first)  # the same rate held: inserted exactly there
    assert log.times == [first] and model.n == 2
    model.set_length_rate_command(-0.01)  # retrieving: no insertion ahead
    model.advance(first + 1.0)
    assert model.next_event_time() == math.inf


@pytest.mark.parametrize("integrator", list(Integrator), ids=lambda i: i.name.lower())
def test_external_rate_inserts_where_the_held_rates_say_inside_any_step(integrator):
    """A host that ignores the announcement and changes the rate at every step: the
    insertions are made inside the steps at the instants the length history gives (the
    closed form of the held rate, no search; measured: identical, with each integrator),
    so a landing missed is never an event missed."""
    # ROS34PW2 is for a damped chain only (parameters.py); damping moves no insertion
    damping = 4.51 if integrator == Integrator.ROS34PW2 else 0.0
    params = TetherParameters(mode=Mode.EXTERNAL_RATE, integrator=integrator.value,
                              segment_damping=damping)
    model = TetherModel(params)
    log = InsertionLog(model)
    rates = [changing_rate(k) for k in range(MODE2_STEPS)]
    for k, rate in enumerate(rates):
        model.set_length_rate_command(rate)
        model.advance((k + 1) * MODE2_H)
    expected = held_insertions(params, rates, MODE2_H)
    assert len(expected) == 3 and all(t % MODE2_H != 0 for t in expected)
    assert log.times == pytest.approx(expected, rel=1e-12, abs=0)


def test_a_restored_state_announces_its_own_next_event():
    """Rollback (FMU states, step doubling): the announcement follows the restored state,
    never a value kept from before the restore."""
    model = TetherModel()
    model.advance(8000.0)
    saved, before = model.snapshot(), model.next_event_time()
    model.advance(9000.0)  # past the join at l1 and the first insertion
    after = model.next_event_time()
    assert model.n == 2 and after > 9000.0
    model.restore(saved)
    assert model.next_event_time() == before < after
    model.advance(before)
    assert model.next_event_time() > before


def test_stationkeeping_announces_nothing():
    model = TetherModel(TetherParameters(mode=Mode.STATIONKEEPING,
                                         stationkeeping_length=600.0))
    model.advance(100.0)
    assert model.n == 3 and model.next_event_time() == math.inf


# ---- the FMU faces ----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["TetherSpacecraft", "PointingElectronics"])
def test_next_event_time_is_declared_by_the_convention(name):
    path = fmu_path(name)
    fmu_checks.assert_valid(path)
    v = next(v for v in read_model_description(str(path)).modelVariables
             if v.name == "next_event_time")
    assert (v.type, v.causality, v.variability, v.initial, v.unit) == (
        "Real", "output", "discrete", "calculated", "s")
    assert "next" in v.description and v.start is None


def test_the_tether_fmu_lands_on_its_announced_events_from_a_late_start_time():
    """Start time 100 s (the sum start + event time costs an ulp, which the face takes
    back), 50 s steps cut at each announcement: n_particles steps up exactly at the
    announced insertions, every announcement is after the current time, and 1e300 once
    none is ahead."""
    start, h = 100.0, 50.0
    core = law_events(TetherParameters())
    with FmuInstance(fmu_path("TetherSpacecraft"), "late") as fmu:
        fmu.initialize(start_time=start)
        t, announced, steps_up = start, [], []
        particles = fmu.get(["n_particles"])[0]
        while t < start + 11100.0:
            event = fmu.get(["next_event_time"])[0]
            assert event > t
            h_now = h
            if event <= t + h:
                h_now = event - t
                announced.append(event)
            fmu.step(t, h_now)
            t += h_now
            now = fmu.get(["n_particles"])[0]
            if now != particles:
                steps_up.append(t)
            particles = now
        assert fmu.get(["next_event_time"])[0] == NO_EVENT
    assert announced == pytest.approx([start + e for e, _ in core], rel=1e-12)
    assert steps_up == [a for a, (_, what) in zip(announced, core, strict=True)
                        if what.startswith("insertion")]


def test_the_tether_fmu_in_mode_2_announces_the_insertion_of_the_rate_set_now():
    """Before the first step too (the rate set is the one the step will hold); after it,
    where the rate held on inserts; a step to there inserts at its end."""
    params = TetherParameters()
    with FmuInstance(fmu_path("TetherSpacecraft"), "mode2") as fmu:
        fmu.initialize({"mode": 2})
        assert fmu.get(["next_event_time"])[0] == NO_EVENT  # the command's start value, 0
        fmu.set({"length_rate_command": 2.0})
        assert fmu.get(["next_event_time"])[0] == pytest.approx(
            insertion_under(params, 0.0, params.initial_length, 1, 2.0), rel=1e-12)
        fmu.step(0.0, 1.0)
        event = fmu.get(["next_event_time"])[0]
        length = fmu.get(["length"])[0]
        assert event == pytest.approx(insertion_under(params, 1.0, length, 1, 2.0),
                                      rel=1e-12)
        fmu.step(1.0, event - 1.0)
        assert fmu.get(["n_particles"])[0] == 2
        assert fmu.get(["length"])[0] == pytest.approx(
            params.segment_length + params.insertion_offset, rel=1e-12)


def test_the_tether_fmu_in_mode_2_re_announces_when_the_rate_changes():
    """A host that changes the rate at every grid step and lands on the announcements:
    read right after a step, the announcement is the insertion under the rate just held
    (held on); read after the new rate is set, the insertion under that one. A step to it
    inserts at its end; a step short of it inserts nothing (no event stepped over); the
    landings are the insertions the length history gives, and nothing else."""
    params = TetherParameters()
    rates = [changing_rate(k) for k in range(MODE2_STEPS)]
    landed = []
    with FmuInstance(fmu_path("TetherSpacecraft"), "mode2-changing") as fmu:
        fmu.initialize({"mode": 2})
        t, held = 0.0, 0.0
        for k, rate in enumerate(rates):
            grid = (k + 1) * MODE2_H
            while t < grid:
                length, n = fmu.get(["length", "n_particles"])
                for value in (held, rate):
                    if value != held:
                        fmu.set({"length_rate_command": value})
                    expected = insertion_under(params, t, length, int(n), value)
                    announced = fmu.get(["next_event_time"])[0]
                    if expected == math.inf:
                        assert announced == NO_EVENT, (t, value)
                    else:
                        assert announced == pytest.approx(expected, rel=1e-12), (t, value)
                held = rate
                end = announced if announced < grid else grid
                fmu.step(t, end - t)
                t = end
                inserted = fmu.get(["n_particles"])[0] - n
                assert inserted == (1 if end == announced else 0), (t, announced)
                if inserted:
                    landed.append(t)
    assert landed == pytest.approx(held_insertions(params, rates, MODE2_H), rel=1e-12)
    assert len(landed) == 3


def master_mode2_run(fmi3: bool) -> tuple[dict, dict, TetherParameters, dict]:
    """The master (fixed 10 s steps, Jacobi, zoh) with the tether in mode 2 on the FMI 2
    or FMI 3 twin, its rate command from AttitudeRamp's rate output, a signal source:
    1 + 0.503 cos(2 pi 0.01 t) m/s, sampled at each communication point and held."""
    from conftest import FMU_DIR

    from cosim.fmi.build import FMI3_FOLDER
    from cosim.master import Connection, Master, MasterSettings
    from cosim.master.system import System

    tether = (FMU_DIR / FMI3_FOLDER / "TetherSpacecraft.fmu" if fmi3
              else fmu_path("TetherSpacecraft"))
    ramp = {"rate": 1.0, "amplitude": 8.0, "frequency": 0.01}
    system = System({"ramp": FmuInstance(fmu_path("AttitudeRamp"), "ramp"),
                     "tether": FmuInstance(tether, "tether")},
                    [Connection("ramp", "attitude_rate", "tether", "length_rate_command")])
    try:
        system.initialize({"ramp": ramp, "tether": {"mode": 2}})
        columns, metadata = Master(system, MasterSettings(MODE2_H)).run(
            MODE2_H * MODE2_STEPS, [("tether", "length"), ("tether", "n_particles")])
    finally:
        system.free()
    return columns, metadata, TetherParameters(), ramp


@pytest.mark.parametrize("fmi3", [False, True], ids=["fmi2", "fmi3"])
def test_the_master_lands_on_every_insertion_under_a_changing_rate_command(fmi3):
    """Mode 2, the rate input changing at every communication point: the insertion
    instants, recomputed from the length history (the source's rate at each
    communication point, held to the next), are all communication points (to 1e-12
    relative), and the master landed nowhere else. The recomputed length is the
    recorded one at every grid point."""
    columns, metadata, params, ramp = master_mode2_run(fmi3)
    landed = metadata["events_landed"]
    grid = [k * MODE2_H for k in range(MODE2_STEPS + 1)]
    points = sorted(grid + landed)
    omega = 2 * math.pi * ramp["frequency"]
    length, n, insertions, at_grid = params.initial_length, 1, [], {0.0: params.initial_length}
    for a, b in itertools.pairwise(points):
        rate = ramp["rate"] + ramp["amplitude"] * omega * math.cos(omega * a)
        while (event := insertion_under(params, a, length, n, rate)) <= b * (
                1 + 1e-12):
            insertions.append(event)
            n += 1
        length += rate * (b - a)
        at_grid[b] = length
    assert len(insertions) == 3
    assert len(landed) == len(insertions), (landed, insertions)
    for t, e in zip(landed, insertions, strict=True):
        assert abs(t - e) <= 1e-12 * e, (t, e)
    assert columns["tether.length"] == pytest.approx([at_grid[t] for t in grid], rel=1e-9)
    assert columns["tether.n_particles"][-1] == 4


def ape_samples(start: float, sample_period: float, divisions: int, steps: int):
    """The APE FMU stepped by a master that accumulates t += h (h = T_s / divisions):
    after each step, (t, next_event_time, drive_command)."""
    rows = []
    with FmuInstance(fmu_path("PointingElectronics"), "ape") as fmu:
        fmu.initialize({"sample_period": sample_period}, start_time=start)
        rows.append((start, *fmu.get(["next_event_time", "drive_command"])))
        t, h = start, sample_period / divisions
        for _ in range(steps):
            fmu.set({"measured_error": 1e-4 * math.sin(7.0 * t)})
            fmu.step(t, h)
            t += h
            rows.append((t, *fmu.get(["next_event_time", "drive_command"])))
    return rows


@pytest.mark.parametrize("start, period, divisions", [
    (0.0, 0.02, 1), (0.37, 0.02, 4), (1234.5, 0.1 / 3, 3)])
def test_the_ape_announces_t0_plus_k_ts_from_an_integer_count(start, period, divisions):
    """20 000 steps: every announcement is exactly start + k T_s with k one more than the
    samples passed (a float sum of steps would be off by ulps after this many), strictly
    after the current time, and the drive command changes only at the announced instants
    (to the 1e-9 s the APE itself allows a master's accumulated time)."""
    steps = 20_000
    rows = ape_samples(start, period, divisions, steps)
    for index, (t, announced, _) in enumerate(rows):
        k = index // divisions + 1
        assert announced == start + k * period, (index, t, announced)
        assert announced > t
    for (_, announced, before), (t, _, after) in itertools.pairwise(rows):
        if after != before:
            assert abs(t - announced) <= 1e-9 * max(1.0, abs(t))
    assert sum(a != b for (*_, a), (*_, b) in itertools.pairwise(rows)) > steps // divisions // 2


def test_the_ape_core_counts_its_sample_instants():
    core = PointingElectronics(ApeParameters(sample_period=0.02))
    assert core.next_sample == 1
    assert core.next_sample_index(0.0) == 1
    assert core.next_sample_index(0.02 * 3 - 1e-15) == 4  # within tolerance: sample 3 is now
    assert core.next_sample_index(0.05) == 3
    core.step(0.0, 0.01, 0.0, True)
    assert core.next_sample == 1
    core.step(0.01, 0.01, 0.0, True)
    assert core.next_sample == 2


def test_the_master_lands_on_every_event_of_the_deployment_scenario():
    """End to end: `orchestration/deployment.ssd` (the real tether FMU, the C executor,
    fixed 0.5 s steps): every join and insertion of the length law is a communication
    point, to 1e-12 relative, and there is no other landing."""
    from cosim.scenarios import runner

    columns, metadata = runner.run(ORCHESTRATION / "deployment.ssd")
    landed = metadata["events_landed"]
    expected = [t for t, _ in law_events(TetherParameters(alpha=0.7))]
    assert len(landed) == len(expected), (landed, expected)
    for t, e in zip(landed, expected, strict=True):
        assert abs(t - e) <= 1e-12 * e, (t, e)
    assert metadata["reached_time"] == 21600.0
    assert columns["tether.n_particles"][-1] == 4
