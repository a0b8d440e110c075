"""Emulated barometer: ISA static pressure at the true altitude, drift and noise.

Outputs absolute pressure (hPa), pressure altitude (m) and air temperature (degC), the
HIL_SENSOR ``abs_pressure`` / ``pressure_alt`` / ``temperature`` quantities.

The ISA here is a private, self-contained copy of the 1976 standard atmosphere's two lowest
layers (troposphere to 11 km geopotential, isothermal to 20 km), so this module does not
depend on when ``sitl.environment`` lands. Geometric altitude is converted to geopotential
before the ISA, so "pressure altitude" below is the *geometric* ISA altitude of the measured
pressure (reference 1013.25 hPa): on an ISA day with no sensor error it equals the true
altitude. The pressure is ISA at the true altitude also when ``temperature_offset_K`` is set
(the offset changes only the reported temperature).
"""

from __future__ import annotations

import math

from sitl.sensors._util import RngLike, as_generator
from sitl.sensors.config import BaroConfig

_P0_PA = 101325.0
_T0_K = 288.15
_LAPSE_K_M = 0.0065
_G0_M_S2 = 9.80665
_R_AIR_J_KG_K = 287.05287
_R_EARTH_GEOPOT_M = 6356766.0
_H_TROPO_M = 11000.0
_T_TROPO_K = _T0_K - _LAPSE_K_M * _H_TROPO_M  # 216.65
_EXP = _G0_M_S2 / (_R_AIR_J_KG_K * _LAPSE_K_M)  # 5.25588
_P_TROPO_PA = _P0_PA * (_T_TROPO_K / _T0_K) ** _EXP  # 22632.06
_STRAT_SCALE_M = _R_AIR_J_KG_K * _T_TROPO_K / _G0_M_S2
_KELVIN = 273.15


def _geopotential_m(h_m: float) -> float:
    return _R_EARTH_GEOPOT_M * h_m / (_R_EARTH_GEOPOT_M + h_m)


def _geometric_m(hp_m: float) -> float:
    return _R_EARTH_GEOPOT_M * hp_m / (_R_EARTH_GEOPOT_M - hp_m)


def isa_temperature_pressure(alt_msl_m: float) -> tuple[float, float]:
    """ISA (T_K, p_Pa) at geometric altitude alt_msl_m, valid -500 m ... 20 km."""
    hp = _geopotential_m(alt_msl_m)
    if hp <= _H_TROPO_M:
        t = _T0_K - _LAPSE_K_M * hp
        return t, _P0_PA * (t / _T0_K) ** _EXP
    return _T_TROPO_K, _P_TROPO_PA * math.exp(-(hp - _H_TROPO_M) / _STRAT_SCALE_M)


def isa_pressure_altitude_m(p_pa: float) -> float:
    """Geometric ISA altitude (m) at which the static pressure is p_pa (1013.25 hPa datum)."""
    if p_pa >= _P_TROPO_PA:
        hp = _T0_K / _LAPSE_K_M * (1.0 - (p_pa / _P0_PA) ** (1.0 / _EXP))
    else:
        hp = _H_TROPO_M - _STRAT_SCALE_M * math.log(p_pa / _P_TROPO_PA)
    return _geometric_m(hp)


class Baro:
    """Barometer model. Call :meth:`sample` at ``config.rate_hz`` (the drift uses the actual
    time between calls).

    rng: 1 normal per sample for pressure noise, 1 for the drift, 1 for temperature noise
    (pre-drawn in blocks).
    """

    def __init__(self, config: BaroConfig | None = None, rng: RngLike = 0) -> None:
        cfg = BaroConfig() if config is None else config
        if cfg.rate_hz <= 0.0 or cfg.block_len < 1:
            raise ValueError("BaroConfig.rate_hz and block_len must be positive")
        self.config = cfg
        self._rng = as_generator(rng)
        self._blk: list[float] = []
        self._i = 0
        self._drift_pa = 0.0
        self._t_prev: float | None = None
        self._dt_cached = -1.0
        self._a = 0.0
        self._c = 0.0

    @property
    def drift_pa(self) -> float:
        """Current slow pressure drift, Pa."""
        return self._drift_pa

    def sample(self, t_s: float, alt_msl_m: float) -> tuple[float, float, float]:
        """(abs_pressure_hPa, pressure_alt_m, temperature_degC) at sim time t_s for the true
        geometric altitude alt_msl_m."""
        i = self._i
        if i >= len(self._blk):
            self._blk = self._rng.standard_normal(3 * self.config.block_len).tolist()
            i = 0
        b = self._blk
        self._i = i + 3
        cfg = self.config

        tp = self._t_prev
        self._t_prev = t_s
        if tp is not None and cfg.drift_std_pa > 0.0:
            dt = t_s - tp
            if dt != self._dt_cached:
                self._dt_cached = dt
                self._a = math.exp(-dt / cfg.drift_tau_s) if cfg.drift_tau_s > 0.0 else 0.0
                self._c = math.sqrt(max(0.0, 1.0 - self._a * self._a)) * cfg.drift_std_pa
            self._drift_pa = self._a * self._drift_pa + self._c * b[i + 1]

        t_k, p_pa = isa_temperature_pressure(alt_msl_m)
        p_meas = p_pa + self._drift_pa + cfg.noise_std_pa * b[i]
        temp_c = t_k - _KELVIN + cfg.temperature_offset_K + cfg.temperature_noise_std_K * b[i + 2]
        return p_meas * 0.01, isa_pressure_altitude_m(p_meas), temp_c
