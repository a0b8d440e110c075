"""International Standard Atmosphere (ISA), troposphere plus the isothermal layer above it.

Scalar ``math`` only, so it is cheap enough for the 400 Hz loop. Altitudes are geopotential
metres above mean sea level (MSL); for the few hundred metres a model helicopter flies, the
difference from geometric altitude is negligible (< 0.01 % at 1 km).

Troposphere (-5 000 m <= h <= 11 000 m)::

    T = T0 - lapse * h
    p = p0 * (T / T0) ** (g0 / (R * lapse))
    rho = p / (R * T)

with T0 = 288.15 K, p0 = 101 325 Pa, lapse = 0.0065 K/m, g0 = 9.80665 m/s^2 and
R = 287.05287 J/(kg K), which gives rho0 = 1.2250 kg/m^3 at sea level. Between 11 km and 20 km
the ISA is isothermal (216.65 K) and pressure decays exponentially; that branch is included so
that a runaway simulation does not crash on the altitude, not because the helicopter goes there.
Outside [-5 000, 20 000] m a ValueError is raised.
"""

from __future__ import annotations

import math

#: sea-level standard temperature, K
T0_K = 288.15
#: sea-level standard pressure, Pa
P0_PA = 101325.0
#: troposphere temperature lapse rate, K/m (temperature falls with altitude)
LAPSE_K_M = 0.0065
#: standard gravity, m/s^2
G0_M_S2 = 9.80665
#: specific gas constant of dry air, J/(kg K)
R_AIR_J_KG_K = 287.05287
#: sea-level standard density, kg/m^3 (= P0 / (R T0) = 1.2250)
RHO0_KG_M3 = P0_PA / (R_AIR_J_KG_K * T0_K)
#: top of the troposphere (tropopause), m MSL
TROPOPAUSE_M = 11000.0
#: lowest and highest altitude accepted, m MSL
MIN_ALT_M = -5000.0
MAX_ALT_M = 20000.0

_EXP_P = G0_M_S2 / (R_AIR_J_KG_K * LAPSE_K_M)  # 5.25588, pressure exponent
_EXP_RHO = _EXP_P - 1.0  # 4.25588, density exponent
_T11_K = T0_K - LAPSE_K_M * TROPOPAUSE_M  # 216.65 K
_P11_PA = P0_PA * (_T11_K / T0_K) ** _EXP_P  # 22632 Pa
_K_STRAT = G0_M_S2 / (R_AIR_J_KG_K * _T11_K)  # 1/m, isothermal pressure decay rate


def isa(alt_msl_m: float) -> tuple[float, float, float]:
    """ISA state at an altitude.

    Args:
        alt_msl_m: geopotential altitude above mean sea level, m, in [-5000, 20000].

    Returns:
        (temperature_K, pressure_Pa, density_kg_m3).

    Raises:
        ValueError: altitude outside [-5000, 20000] m.
    """
    h = float(alt_msl_m)
    if h <= TROPOPAUSE_M:
        if h < MIN_ALT_M:
            raise ValueError(f"ISA altitude {h} m below the supported {MIN_ALT_M} m")
        theta = 1.0 - LAPSE_K_M * h / T0_K
        t_k = T0_K * theta
        p_pa = P0_PA * theta**_EXP_P
        return t_k, p_pa, p_pa / (R_AIR_J_KG_K * t_k)
    if h > MAX_ALT_M:
        raise ValueError(f"ISA altitude {h} m above the supported {MAX_ALT_M} m")
    p_pa = _P11_PA * math.exp(-_K_STRAT * (h - TROPOPAUSE_M))
    return _T11_K, p_pa, p_pa / (R_AIR_J_KG_K * _T11_K)


def isa_density(alt_msl_m: float) -> float:
    """ISA air density, kg/m^3, at a geopotential altitude above MSL in m (see :func:`isa`).

    Troposphere fast path: rho = rho0 * (1 - lapse h / T0) ** 4.25588 (1.2191 at 50 m).
    """
    h = alt_msl_m
    if MIN_ALT_M <= h <= TROPOPAUSE_M:
        return RHO0_KG_M3 * (1.0 - LAPSE_K_M * h / T0_K) ** _EXP_RHO
    return isa(h)[2]
