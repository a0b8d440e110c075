"""Simulated atmosphere and wind (truth side of the SITL): ISA, Dryden turbulence, wind field.

* :mod:`sitl.environment.isa`: ISA temperature, pressure, density vs altitude MSL.
* :mod:`sitl.environment.dryden`: Dryden gusts and rotary gusts, body axes (spec §5.15).
* :mod:`sitl.environment.wind`: steady wind + 1-cosine gusts + turbulence, NED and body.
"""

from sitl.environment.dryden import (
    DrydenIntensity,
    DrydenParameters,
    DrydenTurbulence,
    dryden_parameters,
    dryden_psd_u,
    dryden_psd_vw,
)
from sitl.environment.isa import isa, isa_density
from sitl.environment.wind import OneMinusCosineGust, SteadyWind, WindField, WindSample

__all__ = [
    "DrydenIntensity",
    "DrydenParameters",
    "DrydenTurbulence",
    "OneMinusCosineGust",
    "SteadyWind",
    "WindField",
    "WindSample",
    "dryden_parameters",
    "dryden_psd_u",
    "dryden_psd_vw",
    "isa",
    "isa_density",
]
