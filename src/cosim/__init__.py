"""Co-simulation of a tethered-payload deployment and an antenna pointing loop."""

__version__ = "0.1.0"
