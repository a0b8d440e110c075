"""Wind field: steady wind + scheduled discrete "1-cosine" gusts + optional Dryden turbulence.

Frames and conventions
----------------------
* A wind vector is the **velocity of the air mass relative to the ground**, m/s. In NED it is
  (north, east, down); in body axes (x forward, y starboard, z down) it is
  ``L_BI @ wind_ned`` with ``L_BI`` = :func:`sitl.common.frames.dcm_ned_to_body` (rows map NED
  to body). The model's air-relative velocity is ``u_a = u - u_wind`` (spec §1).
* Steady wind is specified meteorologically: ``from_deg`` is the direction the wind blows
  **from**, clockwise from true north. A 10 m/s wind from north (0 deg) is
  ``wind_ned = (-10, 0, 0)`` (the air moves south); from east (90 deg) it is ``(0, -10, 0)``.
  ``down_m_s`` is the vertical air velocity along NED down (positive = downdraft).
* A 1-cosine gust is a full pulse ``A/2 * (1 - cos(2 pi (t - t0)/T))`` for t0 <= t <= t0 + T,
  zero outside: it starts and ends at zero with zero slope and peaks at ``A`` (an NED vector)
  at t0 + T/2.
* Dryden turbulence is generated in body axes (spec §7 step 3) and added there; its NED
  value is ``L_BI^T @ (u_g, v_g, w_g)``.

Purity and time
---------------
:meth:`WindField.mean_wind_ned` is a pure function of sim time. Turbulence is a filtered random
process sampled on a fixed grid of step ``dt`` (the :class:`DrydenTurbulence` step); the field
advances it lazily to the sample that holds at the queried sim time (``k = floor(t/dt)``, a
zero-order hold), so repeated or intermediate queries inside one step (RK4 stages) see the
same sample, and the sample sequence depends only on the seed and the airspeed/height passed.
Queries must not go back in time past the current sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from sitl.environment.dryden import DrydenTurbulence

Vec3 = tuple[float, float, float]
Dcm = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

#: tolerance, in steps, when mapping a sim time onto the turbulence sample grid
_GRID_EPS = 1e-6


@dataclass(frozen=True)
class SteadyWind:
    """Constant wind.

    Attributes:
        speed_m_s: horizontal wind speed, m/s (>= 0).
        from_deg: direction the wind blows FROM, deg clockwise from true north.
        down_m_s: vertical air velocity, NED down, m/s (positive = downdraft).
    """

    speed_m_s: float = 0.0
    from_deg: float = 0.0
    down_m_s: float = 0.0

    def ned(self) -> Vec3:
        """Wind velocity (north, east, down), m/s: (-V cos(from), -V sin(from), down)."""
        d = math.radians(self.from_deg)
        return (-self.speed_m_s * math.cos(d), -self.speed_m_s * math.sin(d), self.down_m_s)


@dataclass(frozen=True)
class OneMinusCosineGust:
    """Discrete gust A/2 (1 - cos(2 pi (t - start)/duration)) on [start, start + duration].

    Attributes:
        start_s: sim time the gust begins, s.
        duration_s: total gust length, s (> 0); the peak is at start + duration/2.
        amplitude_ned_m_s: peak wind velocity added, NED, m/s.
    """

    start_s: float
    duration_s: float
    amplitude_ned_m_s: Vec3

    def __post_init__(self) -> None:
        if not self.duration_s > 0.0:
            raise ValueError("gust duration_s must be > 0")

    def ned(self, t_s: float) -> Vec3:
        """Gust wind velocity at sim time t_s, NED, m/s (zero outside the gust)."""
        tau = t_s - self.start_s
        if tau <= 0.0 or tau >= self.duration_s:
            return (0.0, 0.0, 0.0)
        s = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / self.duration_s))
        a = self.amplitude_ned_m_s
        return (s * a[0], s * a[1], s * a[2])


class WindSample(NamedTuple):
    """Wind at one sim time. Velocities in m/s, rates in rad/s.

    ned: total wind, NED. body: total wind, body axes (what the aero model subtracts).
    turbulence_body: the Dryden part (u_g, v_g, w_g), body axes (zero without turbulence).
    q_g, r_g: rotary gusts, body axes (zero without turbulence).
    """

    ned: Vec3
    body: Vec3
    turbulence_body: Vec3
    q_g: float
    r_g: float


class WindField:
    """Steady wind + a schedule of 1-cosine gusts + optional Dryden turbulence.

    Args:
        steady: the steady wind (None = calm).
        gusts: discrete gusts; overlapping gusts add.
        turbulence: a :class:`DrydenTurbulence` owned by this field (None = no turbulence).
            Its ``dt_s`` is the turbulence sample interval.
    """

    def __init__(self, steady: SteadyWind | None = None,
                 gusts: Sequence[OneMinusCosineGust] = (),
                 turbulence: DrydenTurbulence | None = None) -> None:
        self.steady = steady if steady is not None else SteadyWind()
        self.gusts = tuple(gusts)
        self.turbulence = turbulence
        self._steady_ned = self.steady.ned()
        self._k = 0  # index of the current turbulence sample (time k * dt)

    def mean_wind_ned(self, t_s: float) -> Vec3:
        """Steady wind plus active gusts at sim time t_s, NED, m/s (pure; no turbulence)."""
        n, e, d = self._steady_ned
        for g in self.gusts:
            if g.start_s < t_s < g.start_s + g.duration_s:
                gn, ge, gd = g.ned(t_s)
                n += gn
                e += ge
                d += gd
        return (n, e, d)

    def turbulence_body(self, t_s: float, airspeed_m_s: float, alt_agl_m: float) -> Vec3:
        """Dryden gusts (u_g, v_g, w_g), body axes, m/s, of the sample holding at t_s.

        Advances the turbulence filter to sample ``floor(t_s/dt)`` using the given airspeed
        (m/s) and height above ground (m) for every step taken. Raises ValueError when t_s lies
        before the current sample.
        """
        turb = self.turbulence
        if turb is None:
            return (0.0, 0.0, 0.0)
        k = math.floor(t_s / turb.dt_s + _GRID_EPS)
        if k < self._k:
            raise ValueError(f"wind queried at t={t_s} s, before the current turbulence sample "
                             f"t={self._k * turb.dt_s} s")
        for _ in range(k - self._k):
            turb.step(airspeed_m_s, alt_agl_m)
        self._k = k
        return turb.u_g, turb.v_g, turb.w_g

    def sample(self, t_s: float, dcm_ned_to_body: Dcm, airspeed_m_s: float = 0.0,
               alt_agl_m: float = 50.0) -> WindSample:
        """Total wind at sim time t_s in NED and body axes.

        Args:
            t_s: sim time, s (non-decreasing between calls when turbulence is on).
            dcm_ned_to_body: L_BI, rows map NED to body (sitl.common.frames.dcm_ned_to_body).
            airspeed_m_s: airspeed V0 for the turbulence filters, m/s.
            alt_agl_m: height above ground for the turbulence scale lengths, m.
        """
        wn, we, wd = self.mean_wind_ned(t_s)
        r0, r1, r2 = dcm_ned_to_body
        bu = r0[0] * wn + r0[1] * we + r0[2] * wd
        bv = r1[0] * wn + r1[1] * we + r1[2] * wd
        bw = r2[0] * wn + r2[1] * we + r2[2] * wd
        if self.turbulence is None:
            return WindSample((wn, we, wd), (bu, bv, bw), (0.0, 0.0, 0.0), 0.0, 0.0)
        ug, vg, wg = self.turbulence_body(t_s, airspeed_m_s, alt_agl_m)
        wn += r0[0] * ug + r1[0] * vg + r2[0] * wg
        we += r0[1] * ug + r1[1] * vg + r2[1] * wg
        wd += r0[2] * ug + r1[2] * vg + r2[2] * wg
        return WindSample((wn, we, wd), (bu + ug, bv + vg, bw + wg), (ug, vg, wg),
                          self.turbulence.q_g, self.turbulence.r_g)

    def wind_ned(self, t_s: float, dcm_ned_to_body: Dcm | None = None,
                 airspeed_m_s: float = 0.0, alt_agl_m: float = 50.0) -> Vec3:
        """Total wind at t_s, NED, m/s. Without turbulence the attitude is not needed (pass
        None); with turbulence it is, to rotate the body-axis gusts into NED."""
        if self.turbulence is None:
            return self.mean_wind_ned(t_s)
        if dcm_ned_to_body is None:
            raise ValueError("dcm_ned_to_body is required when turbulence is on")
        return self.sample(t_s, dcm_ned_to_body, airspeed_m_s, alt_agl_m).ned

    def wind_body(self, t_s: float, dcm_ned_to_body: Dcm, airspeed_m_s: float = 0.0,
                  alt_agl_m: float = 50.0) -> Vec3:
        """Total wind at t_s, body axes, m/s: L_BI @ mean_wind_ned + (u_g, v_g, w_g)."""
        return self.sample(t_s, dcm_ned_to_body, airspeed_m_s, alt_agl_m).body
