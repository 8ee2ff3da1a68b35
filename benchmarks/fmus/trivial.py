"""Trivial: a plain pythonfmu FMU (y = u + current time at each step, nothing else), to
measure what a master or a bridge costs. Its output changes at every step whatever the
input, so a master that skips unchanged inputs skips nothing here.

y is computed in the step, so it does not depend on u directly; the ModelStructure says so
(pythonfmu 0.7 writes no dependencies, which importers read as dependent on every input),
and a chain of these closed into a ring is no algebraic loop."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Trivial(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        self.y = self.u + current_time
        return True

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        for unknown in root.find("ModelStructure").iter("Unknown"):
            unknown.set("dependencies", "")
        return root
