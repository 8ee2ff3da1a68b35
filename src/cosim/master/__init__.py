"""The co-simulation master: FMUs driven through FMPy's low-level FMU2Slave."""

from cosim.master.instance import FmuInstance, LogMessage
from cosim.master.master import Master, MasterSettings
from cosim.master.system import AlgebraicLoopError, Connection, System

__all__ = ["AlgebraicLoopError", "Connection", "FmuInstance", "LogMessage", "Master",
           "MasterSettings", "System"]
