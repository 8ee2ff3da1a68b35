"""The co-simulation master: FMUs driven through FMPy's low-level FMU2Slave."""

from cosim.master.instance import FmuInstance, LogMessage

__all__ = ["FmuInstance", "LogMessage"]
