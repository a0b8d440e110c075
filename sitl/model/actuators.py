"""Blade-pitch servos (spec §5.12, (2.76)) with position and rate limits and actuator faults.

Each channel is H(s) = (s/z + 1)/(s/p + 1) * wn^2/(s^2 + 2 zeta wn s + wn^2): a lead-lag
state z (z_dot = p (c - z), output (p/z) c + (1 - p/z) z) driving a second-order servo with
position y and rate y_dot. The output is y clipped to the channel range; the rate is clipped
to the slew limit. A fault scales and biases the command, or freezes the output.
"""

from __future__ import annotations

import math

from .faults import ActuatorFault
from .options import ModelOptions
from .params import XCellParams
from .state import SERVO0


def servo_channels(p: XCellParams, o: ModelOptions, faults: tuple[ActuatorFault, ...]):
    """Per-channel constant tuples (eff, bias, stuck, lo, hi, rate, wn2, two_zeta_wn, pole,
    ratio, lead_lag) for lon, lat, col, ped."""
    chans = []
    for ch, (lo, hi) in enumerate(o.limits.ranges()):
        tail = ch == 3
        wn = p.servo_wn_tail if tail else p.servo_wn_cyc
        zeta = p.servo_zeta_tail if tail else p.servo_zeta_cyc
        rate = o.limits.rate_tail_rad_s if tail else o.limits.rate_cyc_rad_s
        f = faults[ch]
        if not math.isnan(f.rate_limit_rad_s):
            rate = f.rate_limit_rad_s
        lead_lag = (not tail) or o.tail_lead_lag
        chans.append((
            f.effectiveness, f.bias_rad, f.stuck_rad, lo, hi, rate, wn * wn, 2.0 * zeta * wn,
            p.servo_lead_pole, p.servo_lead_pole / p.servo_lead_zero, lead_lag,
        ))
    return tuple(chans)


def make_servo_bank(p: XCellParams, o: ModelOptions, faults: tuple[ActuatorFault, ...]):
    """Closures ``positions(x)`` -> 4 blade pitches (rad) and ``derivatives(x, commands, dx)``
    writing the 12 servo-state derivatives into ``dx`` (commands: 4 floats, rad)."""
    chans = servo_channels(p, o, faults)
    idx = tuple(SERVO0 + 3 * ch for ch in range(4))
    pos_consts = tuple((c[2], c[3], c[4], i + 1) for c, i in zip(chans, idx))
    der_consts = tuple((c, i) for c, i in zip(chans, idx))

    def positions(x):
        out = []
        for stuck, lo, hi, iy in pos_consts:
            if stuck == stuck:  # not NaN
                out.append(stuck)
                continue
            y = x[iy]
            out.append(lo if y < lo else (hi if y > hi else y))
        return out

    def derivatives(x, commands, dx):
        for (c, i), cmd in zip(der_consts, commands):
            eff, bias, stuck, lo, hi, rate, wn2, tzw, pole, ratio, lead_lag = c
            if stuck == stuck:
                dx[i] = dx[i + 1] = dx[i + 2] = 0.0
                continue
            cmd = eff * cmd + bias
            z = x[i]
            y = x[i + 1]
            yd = x[i + 2]
            if lead_lag:
                dx[i] = pole * (cmd - z)
                lead = ratio * cmd + (1.0 - ratio) * z
            else:
                dx[i] = 0.0
                lead = cmd
            ydd = wn2 * (lead - y) - tzw * yd
            if yd > rate:
                y_dot = rate
                if ydd > 0.0:
                    ydd = 0.0
            elif yd < -rate:
                y_dot = -rate
                if ydd < 0.0:
                    ydd = 0.0
            else:
                y_dot = yd
            if (y >= hi and y_dot > 0.0) or (y <= lo and y_dot < 0.0):
                y_dot = 0.0
                ydd = -tzw * yd * 4.0
            dx[i + 1] = y_dot
            dx[i + 2] = ydd

    return positions, derivatives


def direct_positions(faults: tuple[ActuatorFault, ...]):
    """With actuators bypassed: closure ``positions(commands)`` -> 4 blade pitches (rad)."""
    consts = tuple((f.effectiveness, f.bias_rad, f.stuck_rad) for f in faults)

    def positions(commands):
        return [s if s == s else e * c + b for (e, b, s), c in zip(consts, commands)]

    return positions
