"""Automatic excitation for the reconfiguration (``XC_RFC_EXCITE``): short, bounded,
closed-loop 3211 multisteps so that the online estimates of the control derivatives move.

Why: in a calm hover the cyclic is near trim and the controller's answer is correlated with
the states, so the identification has nothing to see -- after a 50 % loss of lon cyclic
effectiveness the live A_lon moved only to ~0.8x nominal in 20 s, and a redesign on that
model cannot compensate what the estimates do not show. A 3211 of 0.01 rad on one cyclic
axis identifies A_lon / B_lat to a few per cent (issue 10 note: A_lon -3.4 % in hover).

Policy (``policy``): 0 off; 1 after an unexplained residual -- a detected fault, on the axes
the faulted residual points to (:data:`AXES_OF_CHANNEL`), or a hover position error (the
manager requests both cyclic axes); 2 the same, and periodically every ``period_s`` of steady hover
on both cyclic axes (a loss of cyclic effectiveness does not show in the hover residuals: the
periodic run is what detects it, through the estimate moving away from nominal).

Each axis is one :class:`autopilot.sysid.Manoeuvre` (the SYSTEMID waveform core, closed loop:
the injection is added on top of the live controller output): a ``settle_s`` wait, the 3211 of
``magnitude_rad`` with unit ``t_unit_s`` (7 units), ``fade_s`` of fade-out. Axes run one after
the other. Bounds: a run starts only in a steady hover (the caller says when: flying, a hover
mode, no manoeuvre, ground speed below ``max_speed_m_s``; once running, below
``continue_factor`` x it: a faulted vehicle drifts); it stops at once, with no further
injection, when the hover stops being steady (a leg starts, a mode change) or the roll or pitch
leaves +-``abort_tilt_rad``; the magnitude is bounded by the SYSTEMID limits (0.1 rad cyclic).
Pure: no clocks, no I/O; the manager calls :meth:`update` once per control step and the flight
core :meth:`apply` to the blade pitches.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from autopilot.sysid import ABORT_TILT_RAD, AXIS_NAMES, MAX_MAGNITUDE, Manoeuvre, SystemIdConfig

#: SYSTEMID axes (1 lon, 2 lat, 3 col, 4 ped) a faulted residual channel points to; the
#: monitor's channels are p q r f_x f_y f_z, then the same six as power features
AXES_OF_CHANNEL = {0: (2,), 1: (1,), 2: (4,), 3: (1,), 4: (2,), 5: (3,)}
CYCLIC_AXES = (1, 2)


@dataclass(frozen=True)
class ExcitationConfig:
    """See module docstring (SI units)."""

    policy: int = 0
    magnitude_rad: float = 0.005
    period_s: float = 20.0
    #: 0.2 s units (a 1.4 s 3211): the flapping (tau ~0.05 s) is excited, the attitude less --
    #: a closed-loop 0.01 rad 3211 with 0.3 s units pitched the hovering X-Cell 15 deg (SITL)
    t_unit_s: float = 0.2
    settle_s: float = 1.0
    fade_s: float = 1.0
    #: the SYSTEMID bound (autopilot.sysid.ABORT_TILT_RAD, 20 deg): a vehicle that a cyclic
    #: loss of effectiveness has set oscillating must still be measurable
    abort_tilt_rad: float = ABORT_TILT_RAD
    #: a run starts below this ground speed and is stopped above ``continue_factor`` x it
    max_speed_m_s: float = 2.0
    continue_factor: float = 2.5
    #: guidance acceleration above which the hover is a manoeuvre (m/s^2; the legs accelerate
    #: at WPNAV_ACCEL 2.5 m/s^2, a position hold correcting a 1-2 m error asks ~1 m/s^2)
    manoeuvre_acc_m_s2: float = 2.0

    def problems(self) -> list[str]:
        out = []
        if self.policy not in (0, 1, 2):
            out.append(f"policy {self.policy} not 0-2")
        if not (0.0 < self.magnitude_rad <= min(MAX_MAGNITUDE[a] for a in (1, 2, 3))):
            out.append(f"magnitude {self.magnitude_rad:g} rad not in (0, 0.1]")
        if not self.period_s > 0.0 or not self.t_unit_s > 0.0:
            out.append("period and unit must be > 0")
        return out

    def sysid(self, axis: int) -> SystemIdConfig:
        return SystemIdConfig(axis=axis, magnitude=self.magnitude_rad, t_fade_in_s=self.settle_s,
                              t_rec_s=7.0 * self.t_unit_s, t_fade_out_s=self.fade_s, waveform=0,
                              t_unit_s=self.t_unit_s, open_loop=False)


def axes_for_channel(channel: int) -> tuple[int, ...]:
    """Axes to excite after a fault on monitor feature ``channel`` (bias 0-5 or power 6-11);
    an unknown channel: both cyclic axes."""
    return AXES_OF_CHANNEL.get(channel % 6, CYCLIC_AXES) if channel >= 0 else CYCLIC_AXES


class AutoExcitation:
    """The queue of requested axes and the manoeuvre running (module docstring)."""

    def __init__(self, cfg: ExcitationConfig = ExcitationConfig()) -> None:
        self.cfg = cfg
        self.queue: deque[tuple[int, str]] = deque()
        self.manoeuvre: Manoeuvre | None = None
        self.reason = ""
        self.next_periodic_t: float | None = None
        #: (t_s, "start" | "done" | "abort", axis name, reason) for the manager's STATUSTEXTs
        self.events: list[tuple[float, str, str, str]] = []

    @property
    def active(self) -> bool:
        return self.manoeuvre is not None

    @property
    def busy(self) -> bool:
        """Running or about to run (the fault monitor pauses meanwhile)."""
        return self.manoeuvre is not None or bool(self.queue)

    def configure(self, cfg: ExcitationConfig) -> None:
        """New parameters (a running manoeuvre finishes with the old ones)."""
        if cfg != self.cfg:
            if cfg.policy != 2:
                self.next_periodic_t = None
            if cfg.policy == 0:
                self.queue.clear()
            self.cfg = cfg

    def request(self, axes: Iterable[int], reason: str) -> None:
        """Queue ``axes`` (SYSTEMID numbering 1-4) unless policy 0; an axis already queued or
        running is not added twice."""
        if self.cfg.policy == 0:
            return
        running = self.manoeuvre.cfg.axis if self.manoeuvre is not None else None
        for a in axes:
            if a in (1, 2, 3, 4) and a != running and all(q != a for q, _ in self.queue):
                self.queue.append((a, reason))

    def stop(self, t_s: float, why: str = "stopped") -> None:
        """End the running manoeuvre now and forget the queue."""
        if self.manoeuvre is not None:
            self.events.append((t_s, "abort", AXIS_NAMES[self.manoeuvre.cfg.axis], why))
        self.manoeuvre = None
        self.queue.clear()

    def update(self, t_s: float, steady: bool, euler_rad: Sequence[float]) -> None:
        """Once per control step: start, finish or abort (``steady``: a hover the excitation may
        run in, see module docstring)."""
        c = self.cfg
        if c.policy == 2 and steady:
            if self.next_periodic_t is None:
                self.next_periodic_t = t_s + c.period_s
            elif t_s >= self.next_periodic_t and not self.busy:
                self.request(CYCLIC_AXES, "periodic")
                self.next_periodic_t = t_s + c.period_s
        m = self.manoeuvre
        if m is not None:
            if not steady:
                self.stop(t_s, "hover ended")
            elif abs(euler_rad[0]) > c.abort_tilt_rad or abs(euler_rad[1]) > c.abort_tilt_rad:
                self.stop(t_s, "attitude limit")
            elif m.phase(t_s) == "done":
                self.events.append((t_s, "done", AXIS_NAMES[m.cfg.axis], self.reason))
                self.manoeuvre = None
            return
        if self.queue and steady and c.policy != 0:
            axis, self.reason = self.queue.popleft()
            self.manoeuvre = Manoeuvre(c.sysid(axis), t_s)
            self.events.append((t_s, "start", AXIS_NAMES[axis], self.reason))

    def apply(self, t_s: float, delta: Sequence[float]) -> list[float]:
        """The blade pitches (rad, lon lat col ped) with the injection on the excited axis."""
        m = self.manoeuvre
        out = list(delta)
        if m is None or m.phase(t_s) == "done":
            return out
        inj = m.injection(t_s)
        if math.isfinite(inj):
            out[m.index] += inj
        return out
