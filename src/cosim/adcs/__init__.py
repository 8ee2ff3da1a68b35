"""The antenna pointing loop (ADCS: rf sensor, pointing electronics APE, pointing
mechanism APM, boom mode) and the attitude controller (ACS), one axis per instance.

Plain Python cores; `fmus/` wraps each in an FMU. See docs/adcs-model.md.
"""
