"""TrivialCosim: the trivial FMU (y = u + current time at each step) on the project's slave
base, so its calls take the bridges' full paths (checked values, the state machine), to
measure what a bridge into Python costs per FMI call."""

from cosim.fmi.slave import CosimSlave


class TrivialCosim(CosimSlave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.input("u", *self.attribute(self, "u"), None, "input")
        self.output("y", self.attribute(self, "y")[0], None, "u + current time")

    def build_core(self) -> dict:
        return {}

    def advance(self, current_time: float, step_size: float) -> None:
        self.y = self.u + current_time
