"""SYSTEMID excitation (Copter custom mode 25): the waveform core, no clocks, no I/O.

A manoeuvre injects ``SID_MAGNITUDE`` times a unit waveform on one control axis on top of the
trim and the controller's output, in three phases (sim time from the start):

* fade-in ``SID_T_FADE_IN`` s: the envelope ramps 0 -> 1 (chirp); for the 3211 and the doublet
  the fade-in is a settling wait (a step waveform does not fade) and the waveform starts at its
  end;
* record ``SID_T_REC`` s: full amplitude;
* fade-out ``SID_T_FADE_OUT`` s: the envelope ramps 1 -> 0, then the manoeuvre is done.

Waveforms (``SID_WAVEFORM``): 0 the 3211 multistep (+1 for 3 ``SID_T_UNIT``, -1 for 2, +1 for
1, -1 for 1, then 0: 7 units), 1 the doublet (+1, -1 for one unit each), 2 a logarithmic chirp
``SID_F_START_HZ`` -> ``SID_F_STOP_HZ`` over the record time (the chirp keeps running through
the fade-out at the stop frequency).

Axes (``SID_AXIS``): 1 longitudinal cyclic, 2 lateral cyclic, 3 collective, 4 pedal (tail-rotor
pitch) -- ``SID_MAGNITUDE`` in rad of blade pitch -- and 5 throttle, where the magnitude is a
fraction of the governor's rotor-speed setpoint.

Feedback on the excited axis (``XC_SID_OPENLOOP``): closed-loop identification biases the
estimates (the controller's answer is correlated with the states, so input and output noise
are no longer independent), and the thesis flew its 3211s open loop (on a linear model). With
``XC_SID_OPENLOOP`` = 0 (default, ArduPilot's way) the waveform is added on top of the live
controller output. With 1 the controller's output on the excited axis is frozen for the
recording at its low-pass over the fade-in (the trim it holds, not an instant of its answer to
noise; its integrators and the other three axes keep flying the vehicle) and released again,
with the envelope, over the fade-out. Open loop is not the default because a hovering X-Cell
does not stay put without pitch feedback: a 0.004 rad lon 3211 (T = 0.3 s) pitched it ~12 deg
and drifted it ~6 m in the 2.6 s record, and the recapture at the release overshot to ~35 deg
(SITL, physical profile). The bias closed loop costs is measured in the note of issue 10 (a
few per cent on M_a1, A_a1, A_lon in hover). Either way the run stops, back to the mode it came
from, if roll or pitch leaves +-``ABORT_TILT_RAD``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

AXIS_NAMES = {1: "lon", 2: "lat", 3: "col", 4: "ped", 5: "throttle"}
WAVEFORM_NAMES = {0: "3211", 1: "doublet", 2: "chirp"}
#: largest injection allowed per axis (rad of blade pitch; throttle: setpoint fraction)
MAX_MAGNITUDE = {1: 0.1, 2: 0.1, 3: 0.1, 4: 0.3, 5: 0.1}
#: SYSTEMID stops (back to the previous mode) beyond this roll or pitch (rad)
ABORT_TILT_RAD = 0.35
#: time constant (s) of the low-pass that gives the open-loop hold value over the fade-in
HOLD_TAU_S = 0.5
#: units of a 3211 and of a doublet
UNITS = {0: 7.0, 1: 2.0}


def unit_3211(t_s: float, t_unit_s: float) -> float:
    """The 3211 multistep (+1 3T, -1 2T, +1 T, -1 T), 0 before its start and after 7T."""
    if t_s < 0.0:
        return 0.0
    k = t_s / t_unit_s
    if k < 3.0:
        return 1.0
    if k < 5.0:
        return -1.0
    if k < 6.0:
        return 1.0
    if k < 7.0:
        return -1.0
    return 0.0


def unit_doublet(t_s: float, t_unit_s: float) -> float:
    """+1 for one unit, -1 for the next, then 0."""
    if t_s < 0.0:
        return 0.0
    k = t_s / t_unit_s
    return 1.0 if k < 1.0 else (-1.0 if k < 2.0 else 0.0)


def unit_chirp(t_s: float, f_start_hz: float, f_stop_hz: float, duration_s: float) -> float:
    """sin of the logarithmic sweep f(t) = f0 (f1/f0)^(t/T), held at f1 after T; 0 for t < 0."""
    if t_s < 0.0:
        return 0.0
    k = math.log(f_stop_hz / f_start_hz) / duration_s
    if t_s <= duration_s:
        phase = 2.0 * math.pi * f_start_hz * math.expm1(k * t_s) / k
    else:
        phase = 2.0 * math.pi * (f_start_hz * math.expm1(k * duration_s) / k + f_stop_hz * (t_s - duration_s))
    return math.sin(phase)


@dataclass(frozen=True)
class SystemIdConfig:
    """The SID_* parameters (SI units; see the module docstring)."""

    axis: int = 1
    magnitude: float = 0.01
    t_fade_in_s: float = 1.0
    t_rec_s: float = 5.0
    t_fade_out_s: float = 1.0
    f_start_hz: float = 0.5
    f_stop_hz: float = 5.0
    waveform: int = 0
    t_unit_s: float = 0.3
    open_loop: bool = False

    def problems(self) -> list[str]:
        """Why this configuration cannot fly (empty: it can)."""
        out = []
        if self.axis not in AXIS_NAMES:
            out.append(f"SID_AXIS {self.axis} not 1-5")
        if self.waveform not in WAVEFORM_NAMES:
            out.append(f"SID_WAVEFORM {self.waveform} not 0-2")
        lim = MAX_MAGNITUDE.get(self.axis, 0.1)
        if not (0.0 < self.magnitude <= lim):
            out.append(f"SID_MAGNITUDE {self.magnitude:g} not in (0, {lim:g}]")
        if not (self.t_rec_s > 0.0):
            out.append("SID_T_REC must be > 0")
        if self.t_fade_in_s < 0.0 or self.t_fade_out_s < 0.0:
            out.append("SID_T_FADE_IN/OUT must be >= 0")
        if self.waveform in UNITS:
            if not self.t_unit_s > 0.0:
                out.append("SID_T_UNIT must be > 0")
            elif UNITS[self.waveform] * self.t_unit_s > self.t_rec_s + 1e-9:
                out.append(f"SID_T_REC {self.t_rec_s:g} s shorter than the "
                           f"{WAVEFORM_NAMES[self.waveform]} ({UNITS[self.waveform] * self.t_unit_s:g} s)")
        if self.waveform == 2 and not (0.0 < self.f_start_hz < self.f_stop_hz):
            out.append("SID_F_START_HZ must be > 0 and < SID_F_STOP_HZ")
        return out

    @property
    def duration_s(self) -> float:
        return self.t_fade_in_s + self.t_rec_s + self.t_fade_out_s


class Manoeuvre:
    """One excitation run from sim time ``t0_s`` (see module docstring)."""

    def __init__(self, cfg: SystemIdConfig, t0_s: float) -> None:
        bad = cfg.problems()
        if bad:
            raise ValueError("; ".join(bad))
        self.cfg = cfg
        self.t0_s = t0_s
        self.index = cfg.axis - 1  # 0..4: lon lat col ped throttle
        #: open loop: the controller output the axis is frozen at -- its low-pass (HOLD_TAU_S)
        #: over the fade-in, so the hold is the trim, not an instant of the controller's
        #: response to noise (a frozen instant of a 0.01 rad swing pitches a hovering
        #: X-Cell at tens of deg/s)
        self.held: float | None = None
        self._t_last: float | None = None

    def phase(self, t_s: float) -> str:
        """"fade_in", "record", "fade_out" or "done"."""
        c = self.cfg
        tau = t_s - self.t0_s
        if tau < c.t_fade_in_s:
            return "fade_in"
        if tau < c.t_fade_in_s + c.t_rec_s:
            return "record"
        if tau < c.duration_s:
            return "fade_out"
        return "done"

    def envelope(self, t_s: float) -> float:
        """0..1 amplitude envelope."""
        c = self.cfg
        tau = t_s - self.t0_s
        if tau < 0.0 or tau >= c.duration_s:
            return 0.0
        if tau < c.t_fade_in_s:
            return tau / c.t_fade_in_s if c.waveform == 2 else 1.0
        tau -= c.t_fade_in_s + c.t_rec_s
        if tau < 0.0:
            return 1.0
        return 1.0 - tau / c.t_fade_out_s if c.t_fade_out_s > 0 else 0.0

    def unit(self, t_s: float) -> float:
        """The unit waveform (-1..1) at ``t_s``."""
        c = self.cfg
        tau = t_s - self.t0_s
        if c.waveform == 0:
            return unit_3211(tau - c.t_fade_in_s, c.t_unit_s)
        if c.waveform == 1:
            return unit_doublet(tau - c.t_fade_in_s, c.t_unit_s)
        return unit_chirp(tau, c.f_start_hz, c.f_stop_hz, c.t_fade_in_s + c.t_rec_s)

    def injection(self, t_s: float) -> float:
        """SID_MAGNITUDE x envelope x waveform at ``t_s`` (rad or setpoint fraction)."""
        return self.cfg.magnitude * self.envelope(t_s) * self.unit(t_s)

    def apply(self, t_s: float, controller_output: float) -> float:
        """The excited axis's command: the injection on top of the controller's output, or, open
        loop, on top of the output held at the start (blended back to the live output over
        the fade-out)."""
        inj = self.injection(t_s)
        if not self.cfg.open_loop:
            return controller_output + inj
        ph = self.phase(t_s)
        if self.held is None:
            self.held = controller_output
        elif ph == "fade_in" and self._t_last is not None:
            k = min(1.0, max(0.0, t_s - self._t_last) / HOLD_TAU_S)
            self.held += k * (controller_output - self.held)
        self._t_last = t_s
        if ph == "fade_in":
            return controller_output + inj  # closed loop while the hold value settles
        if ph == "fade_out" or ph == "done":
            k = self.envelope(t_s)  # 1 -> 0: back to the live controller
            return k * self.held + (1.0 - k) * controller_output + inj
        return self.held + inj


#: modes SYSTEMID may be entered from (a hover or a steady hold; never RTL/LAND/take-off)
ENTRY_MODES = ("GUIDED", "LOITER", "POSHOLD", "BRAKE", "ALT_HOLD", "STABILIZE")


def config_from_params(p) -> SystemIdConfig:
    """A :class:`SystemIdConfig` from a FlightParams-like object's ``sid_*`` fields."""
    return SystemIdConfig(axis=int(p.sid_axis), magnitude=float(p.sid_magnitude),
                          t_fade_in_s=float(p.sid_t_fade_in_s), t_rec_s=float(p.sid_t_rec_s),
                          t_fade_out_s=float(p.sid_t_fade_out_s), f_start_hz=float(p.sid_f_start_hz),
                          f_stop_hz=float(p.sid_f_stop_hz), waveform=int(p.sid_waveform),
                          t_unit_s=float(p.sid_t_unit_s), open_loop=bool(p.sid_open_loop))


class SystemIdMode:
    """The SYSTEMID flight mode on a flight core ``fc`` (:class:`autopilot.flight.FlightCore`):
    refusals, the reference it holds, the injection, and the way back.

    While it runs, the vehicle keeps the reference it had (the start point for a hover, the
    velocity target for a forward-speed hold); when the manoeuvre is done the mode goes back
    to the one it came from, flying back to the start point (hover). Any other mode change --
    a pilot's, a failsafe's, the fence's, GCS loss -- ends it at once (the injection stops).
    """

    def __init__(self) -> None:
        self.manoeuvre: Manoeuvre | None = None
        self.prev_mode = ""
        self.start_ned: tuple[float, float, float] | None = None
        self.velocity_hold = False
        #: (t0, t_end) of the last manoeuvre that ran to its end (for logs and tests)
        self.last_completed: tuple[float, float] | None = None

    @property
    def active(self) -> bool:
        return self.manoeuvre is not None

    def refusal(self, fc) -> str | None:
        """Why SYSTEMID cannot start now (None: it can)."""
        if not fc.armed:
            return "SYSTEMID refused: disarmed"
        if fc.landed:
            return "SYSTEMID refused: on the ground"
        if fc.mode not in ENTRY_MODES or fc.phase != "fly":
            return f"SYSTEMID refused: needs a hover or steady hold (mode {fc.mode}, {fc.phase})"
        bad = config_from_params(fc.p).problems()
        if bad:
            return "SYSTEMID refused: " + "; ".join(bad)
        return None

    def start(self, fc) -> str | None:
        """Begin at ``fc.t``; returns the refusal text instead when it cannot."""
        why = self.refusal(fc)
        if why is not None:
            return why
        cfg = config_from_params(fc.p)
        self.manoeuvre = Manoeuvre(cfg, fc.t)
        self.prev_mode = fc.mode
        self.velocity_hold = fc.vel_target is not None
        pos = fc.nav.pos_ned_m
        self.start_ned = (pos[0], pos[1], pos[2])
        if not self.velocity_hold:
            fc._hold_here()
        return None

    def abort(self) -> None:
        """Another mode was selected: stop injecting."""
        self.manoeuvre = None

    def step(self, fc, delta: list[float], throttle: float) -> tuple[list[float], float]:
        """Inject on the excited axis (blade pitches ``delta`` rad, governor ``throttle``)."""
        m = self.manoeuvre
        if m is None:
            return delta, throttle
        t = fc.t
        eu = fc.nav.euler_rad
        if abs(eu[0]) > ABORT_TILT_RAD or abs(eu[1]) > ABORT_TILT_RAD:
            self._finish(fc, "SYSTEMID aborted: attitude limit")
            return delta, throttle
        if m.phase(t) == "done":
            self._finish(fc)
            return delta, throttle
        if self.velocity_hold:
            fc.vel_target_t = t  # the held velocity target does not expire during the run
        if m.index < 4:
            delta = list(delta)
            delta[m.index] = m.apply(t, delta[m.index])
        else:
            throttle = m.apply(t, throttle)
        return delta, throttle

    def _finish(self, fc, text: str = "SYSTEMID done") -> None:
        m = self.manoeuvre
        self.manoeuvre = None
        if text == "SYSTEMID done":
            self.last_completed = (m.t0_s, fc.t)
        fc.mode = self.prev_mode
        if not self.velocity_hold and self.start_ned is not None:
            fc.target_ned = self.start_ned
            fc.guide.set_leg(fc.nav.pos_ned_m, self.start_ned, fc.nav.vel_ned_m_s)
        fc._text(6 if text == "SYSTEMID done" else 4, f"{text}: back to {self.prev_mode}")
