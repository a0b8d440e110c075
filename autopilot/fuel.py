"""The fuel gauge: what the autopilot knows about its fuel, from the fuel-flow sensor alone.

The SITL's fuel-flow sensor (in the feed line between tank and carburettor) sends
BATTERY_STATUS in ArduPilot's fuel-flow battery-monitor convention (1 mAh = 1 ml, 1 A = 1 L/h):
the fuel counted since start (ml) and the flow now. It does not know the tank, so the gauge
assumes the tank was full at start, as ArduPilot's fuel-flow monitor does:

* ``remaining_ml = capacity_ml - consumed_ml`` (BATT_CAPACITY, never below 0), ``fraction``
  = remaining / capacity (0..1);
* ``state``: ``OK``, ``LOW`` (remaining <= BATT_LOW_MAH), ``CRITICAL`` (<= BATT_CRT_MAH),
  ``EMPTY`` (nothing left); a threshold of 0 is off;
* ``time_remaining_s`` = remaining / flow (NaN without a flow);
* ``healthy``: False when no sensor message came for more than ``timeout_s`` (2 s) of sim
  time while the engine should run (armed); the last reading is kept meanwhile.

A leak upstream of the sensor, or a tank that was not full at start, is invisible to the gauge
(it over-reads): the failsafe thresholds are the margin. Pure: sim time is passed in.
"""

from __future__ import annotations

import math

FUEL_OK, FUEL_LOW, FUEL_CRITICAL, FUEL_EMPTY = "OK", "LOW", "CRITICAL", "EMPTY"
FUEL_STATES = (FUEL_OK, FUEL_LOW, FUEL_CRITICAL, FUEL_EMPTY)

#: sim seconds without a sensor message, engine running, before the gauge is unhealthy
SENSOR_TIMEOUT_S = 2.0


class FuelGauge:
    """See the module docstring. Thresholds and capacity in ml; times in sim seconds."""

    def __init__(self, capacity_ml: float = 500.0, low_ml: float = 100.0,
                 critical_ml: float = 50.0, timeout_s: float = SENSOR_TIMEOUT_S) -> None:
        self.capacity_ml = capacity_ml
        self.low_ml = low_ml
        self.critical_ml = critical_ml
        self.timeout_s = timeout_s
        self.consumed_ml = 0.0
        self.flow_ml_h = math.nan
        self.last_sensor_s: float | None = None
        self.messages = 0
        self.healthy = True

    def configure(self, capacity_ml: float, low_ml: float, critical_ml: float) -> None:
        """Set BATT_CAPACITY, BATT_LOW_MAH and BATT_CRT_MAH (ml)."""
        self.capacity_ml = capacity_ml
        self.low_ml = low_ml
        self.critical_ml = critical_ml

    def on_sensor(self, t_s: float, consumed_ml: float, flow_ml_h: float) -> None:
        """A fuel-flow reading at sim time ``t_s``: ml counted since start, flow in ml/h (NaN:
        not measured). Non-finite or negative counts are ignored (a totaliser never reads
        that); a smaller count than before is taken as is (the sensor restarted)."""
        if not (consumed_ml >= 0.0 and consumed_ml < math.inf):
            return
        self.consumed_ml = consumed_ml
        self.flow_ml_h = flow_ml_h if flow_ml_h >= 0.0 and flow_ml_h < math.inf else math.nan
        self.last_sensor_s = t_s
        self.messages += 1
        self.healthy = True

    def update(self, t_s: float, engine_running: bool) -> bool:
        """Re-check the sensor's health at sim time ``t_s``; returns :attr:`healthy`."""
        last = self.last_sensor_s
        if last is not None and t_s < last:  # sim time restarted
            self.last_sensor_s = last = t_s
        self.healthy = not engine_running or (last is not None and t_s - last <= self.timeout_s)
        return self.healthy

    @property
    def remaining_ml(self) -> float:
        rem = self.capacity_ml - self.consumed_ml
        return rem if rem > 0.0 else 0.0

    @property
    def fraction(self) -> float:
        """Remaining fraction of BATT_CAPACITY, 0..1."""
        cap = self.capacity_ml
        return min(1.0, self.remaining_ml / cap) if cap > 0.0 else 0.0

    @property
    def state(self) -> str:
        """OK / LOW / CRITICAL / EMPTY from the remaining fuel and the thresholds."""
        rem = self.remaining_ml
        if rem <= 0.0:
            return FUEL_EMPTY
        if self.critical_ml > 0.0 and rem <= self.critical_ml:
            return FUEL_CRITICAL
        if self.low_ml > 0.0 and rem <= self.low_ml:
            return FUEL_LOW
        return FUEL_OK

    @property
    def time_remaining_s(self) -> float:
        """Remaining fuel at the current flow (s); NaN without a positive flow reading."""
        f = self.flow_ml_h
        return self.remaining_ml * 3600.0 / f if f > 0.0 else math.nan

    def prearm_failure(self) -> str | None:
        """Why the vehicle must not arm (remaining at or below BATT_LOW_MAH), or None."""
        if self.low_ml > 0.0 and self.remaining_ml <= self.low_ml:
            return f"fuel low: {self.remaining_ml:.0f} ml left (BATT_LOW_MAH {self.low_ml:g})"
        return None


__all__ = ["FUEL_CRITICAL", "FUEL_EMPTY", "FUEL_LOW", "FUEL_OK", "FUEL_STATES", "FuelGauge",
           "SENSOR_TIMEOUT_S"]
