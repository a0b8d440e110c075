"""Emulated 3-axis magnetometer: the Earth field at home in body axes, noise and hard iron.

The Earth field is constant over the flying field (NED, from intensity, inclination and
declination in :class:`MagConfig`) and is rotated into body axes with the true 3-2-1 Euler
attitude (:func:`sitl.common.frames.ned_to_body`). Output in gauss (HIL_SENSOR units).
"""

from __future__ import annotations

import math

from sitl.common.frames import ned_to_body
from sitl.sensors._util import RngLike, as_generator
from sitl.sensors.config import MagConfig


def earth_field_ned_gauss(
    intensity_gauss: float, inclination_deg: float, declination_deg: float
) -> tuple[float, float, float]:
    """Earth magnetic field vector in NED (gauss) from total intensity, dip (positive down)
    and declination (positive east)."""
    inc = math.radians(inclination_deg)
    dec = math.radians(declination_deg)
    h = intensity_gauss * math.cos(inc)
    return (h * math.cos(dec), h * math.sin(dec), intensity_gauss * math.sin(inc))


class Mag:
    """Magnetometer model.

    rng: 3 normals at construction (random hard-iron residual), then 3 per sample
    (pre-drawn in blocks).
    """

    def __init__(self, config: MagConfig | None = None, rng: RngLike = 0) -> None:
        cfg = MagConfig() if config is None else config
        if cfg.block_len < 1 or cfg.rate_hz <= 0.0:
            raise ValueError("MagConfig.rate_hz and block_len must be positive")
        self.config = cfg
        self._rng = as_generator(rng)
        z = self._rng.standard_normal(3)
        #: total hard-iron offset in body axes (fixed + drawn residual), gauss
        self.hard_iron_gauss = tuple(
            float(cfg.hard_iron_gauss[k] + cfg.hard_iron_std_gauss * z[k]) for k in range(3)
        )
        #: Earth field in NED, gauss
        self.field_ned_gauss = earth_field_ned_gauss(
            cfg.field_intensity_gauss, cfg.inclination_deg, cfg.declination_deg
        )
        self._sigma = cfg.noise_std_gauss
        self._blk: list[float] = []
        self._i = 0

    def sample(
        self, t_s: float, phi_rad: float, theta_rad: float, psi_rad: float
    ) -> tuple[float, float, float]:
        """Measured field (mx, my, mz) in body axes, gauss, for the true 3-2-1 attitude."""
        i = self._i
        if i >= len(self._blk):
            self._blk = self._rng.standard_normal(3 * self.config.block_len).tolist()
            i = 0
        b = self._blk
        self._i = i + 3
        bx, by, bz = ned_to_body(self.field_ned_gauss, phi_rad, theta_rad, psi_rad)
        hi = self.hard_iron_gauss
        s = self._sigma
        return (bx + hi[0] + s * b[i], by + hi[1] + s * b[i + 1], bz + hi[2] + s * b[i + 2])
