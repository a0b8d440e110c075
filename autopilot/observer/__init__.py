"""Rotor-state observer: a steady-state Kalman observer of the flapping angles a1, b1 from the
gyro, accelerometer, navigation attitude/velocity and the applied commands (spec
rotor-state-observer.md §2, §5.3-5.7; configuration XC-A8S, see :mod:`.models`).

    sched = design_schedule(profile="physical", speeds_m_s=(0, 5, 10, 15, 20))
    obs = RotorStateObserver(sched)
    est = obs.update(gyro_body_rad_s, accel_body_m_s2, delta_cmd_rad, airspeed_m_s, dt_s,
                     euler_rad, vel_body_m_s)
"""

from .observer import ObserverEstimate, RotorStateObserver
from .schedule import ObserverSchedule, design_schedule

__all__ = ["ObserverEstimate", "ObserverSchedule", "RotorStateObserver", "design_schedule"]
