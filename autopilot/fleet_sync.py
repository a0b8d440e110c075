"""The fleet clock, vehicle side (FLEET_PROTOCOL §D): when to publish, wait, release (pure).

Sim time is cut into fleet ticks of ``period_us`` = 1e6 / rate_hz microseconds, a whole
number of HIL steps (2.5 ms). Tick j is at t_j = j * period_us (HIL time_usec). At the step
whose time_usec is t_j the autopilot publishes its state stamped t_j and asks
:meth:`FleetSync.arrive` whether it must wait; while it waits it polls its MAVLink links,
feeds every ``FLEET_TICK`` release (NAMED_VALUE_INT, value j, time_boot_ms t_j / 1000) to
:meth:`FleetSync.on_release` and asks :meth:`FleetSync.poll`: GO (released), WAIT, or LOST
(no release within ``timeout_s`` wall seconds: fly on). :meth:`FleetSync.resend_due` says
when to re-send the tick's state (every ``resend_s`` wall seconds of waiting).

Modes:

* ``start`` - no release ever seen: wait at the first tick (t_0) up to ``timeout_s``, then
  ``free``;
* ``sync`` - wait at every tick until released (a release for a later tick also releases the
  ticks before it);
* ``free`` - clock lost: no waiting. A release for a tick >= the current one puts it back in
  ``sync`` (the current tick itself has passed; the vehicle waits again from the next one).

A release for an older tick than the current one is ignored (``stale``); one whose
time_boot_ms does not match its tick (another rate, a corrupt sender) is ``rejected``. Sim
time going back (SITL restart) starts over in ``start``. Wall times are passed in: this class
reads no clock.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

HIL_STEP_US = 2500
RELEASE_NAME = "FLEET_TICK"


class Decision(enum.Enum):
    GO = "go"
    WAIT = "wait"
    LOST = "lost"


def tick_period_us(rate_hz: float, step_us: int = HIL_STEP_US) -> int:
    """Period of ``rate_hz`` in microseconds; ValueError unless it is a positive whole number
    of ``step_us`` HIL steps (e.g. 10 Hz -> 100000 us = 40 steps; 3 Hz is rejected)."""
    try:
        hz = float(rate_hz)
    except (TypeError, ValueError):
        raise ValueError(f"fleet rate {rate_hz!r} is not a number") from None
    if not (hz > 0.0) or hz == float("inf"):
        raise ValueError(f"fleet rate {rate_hz!r} Hz must be > 0")
    period = 1e6 / hz
    steps = round(period / step_us)
    if steps < 1 or abs(period - steps * step_us) > 1e-6 * period:
        raise ValueError(f"fleet rate {rate_hz!r} Hz: the tick period {period:.3f} us is not a whole "
                         f"number of {step_us} us HIL steps (e.g. 1, 2, 4, 5, 8, 10, 20, 25, 40 Hz)")
    return steps * step_us


def release_ms(tick: int, period_us: int) -> int:
    """time_boot_ms of the release (and of the state) of tick ``tick``: t_j / 1000, truncated
    to the uint32 of MAVLink."""
    return (int(tick) * int(period_us) // 1000) & 0xFFFFFFFF


@dataclass
class FleetCounters:
    releases: int = 0  # accepted releases
    stale: int = 0  # releases for an older tick (ignored)
    rejected: int = 0  # time_boot_ms did not match the tick
    waits: int = 0  # ticks at which the vehicle waited
    losses: int = 0  # timeouts (clock lost, or no first release)
    resyncs: int = 0  # back to sync after a loss


class FleetSync:
    """See module docstring. ``rate_hz``: fleet tick rate (sim time), ``timeout_s``: wall
    seconds of waiting before the clock counts as lost, ``resend_s``: re-send period of the
    tick's state while waiting (wall seconds)."""

    def __init__(self, rate_hz: float, timeout_s: float = 5.0, resend_s: float = 0.25,
                 step_us: int = HIL_STEP_US) -> None:
        self.period_us = tick_period_us(rate_hz, step_us)
        if not timeout_s > 0.0:
            raise ValueError(f"fleet timeout {timeout_s!r} s must be > 0")
        self.timeout_s = float(timeout_s)
        self.resend_s = float(resend_s)
        self.counters = FleetCounters()
        self._reset()

    def _reset(self) -> None:
        self.mode = "start"
        self.released: int | None = None  # highest accepted release
        self.current: int | None = None  # tick index last arrived at
        self.waiting = False
        self._wait_start_s = 0.0
        self._next_resend_s = 0.0

    # -- ticks ------------------------------------------------------------------------------
    def tick_of(self, time_usec: int) -> int | None:
        """j when ``time_usec`` is the fleet tick t_j, else None."""
        return time_usec // self.period_us if time_usec % self.period_us == 0 else None

    def tick_ms(self, tick: int) -> int:
        return release_ms(tick, self.period_us)

    def arrive(self, tick: int, now_wall_s: float) -> bool:
        """The vehicle is at tick ``tick`` (its state for it is published). True: it must wait
        (then :meth:`poll` until GO or LOST)."""
        if self.current is not None and tick < self.current:
            self._reset()  # sim time went back: a new run
        self.current = int(tick)
        self.waiting = False
        if self.mode == "free":
            return False
        if self.released is not None and self.released >= tick:
            return False
        self.waiting = True
        self.counters.waits += 1
        self._wait_start_s = float(now_wall_s)
        self._next_resend_s = float(now_wall_s) + self.resend_s
        return True

    def on_release(self, tick: int, time_boot_ms: int) -> bool:
        """A FLEET_TICK release for ``tick`` arrived; True if it counts."""
        tick = int(tick)
        if tick < 0 or int(time_boot_ms) != self.tick_ms(tick):
            self.counters.rejected += 1
            return False
        if self.current is not None and tick < self.current:
            self.counters.stale += 1
            return False
        self.counters.releases += 1
        if self.released is None or tick > self.released:
            self.released = tick
        if self.mode == "free":
            self.counters.resyncs += 1
        self.mode = "sync"
        return True

    def poll(self, now_wall_s: float) -> Decision:
        """While waiting at the current tick: GO once released, LOST after ``timeout_s`` wall
        seconds (the mode becomes ``free``), else WAIT."""
        if not self.waiting:
            return Decision.GO
        if self.released is not None and self.current is not None and self.released >= self.current:
            self.waiting = False
            return Decision.GO
        if now_wall_s - self._wait_start_s >= self.timeout_s:
            self.waiting = False
            self.mode = "free"
            self.counters.losses += 1
            return Decision.LOST
        return Decision.WAIT

    def resend_due(self, now_wall_s: float) -> bool:
        """True every ``resend_s`` wall seconds while waiting (re-send the tick's state)."""
        if not self.waiting or now_wall_s < self._next_resend_s:
            return False
        self._next_resend_s = float(now_wall_s) + self.resend_s
        return True


def release_of(msg) -> tuple[int, int] | None:
    """(tick, time_boot_ms) if ``msg`` (a pymavlink message) is a FLEET_TICK release."""
    try:
        if msg.get_type() != "NAMED_VALUE_INT":
            return None
        name = msg.name
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        if name.rstrip("\0") != RELEASE_NAME:
            return None
        return int(msg.value), int(msg.time_boot_ms)
    except Exception:
        return None
