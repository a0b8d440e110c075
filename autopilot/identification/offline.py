"""The thesis' identification experiment on our nonlinear model (offline harness, issue 10
item 5). Used by ``xcell-identify``; never by the flying autopilot.

One run: trim the ``thesis``-profile model (which reproduces Appendix A) at hover, 10 or
20 m/s; add a 3211 of amplitude 4e-4 rad (unit 1 s, from t = 0.5 s) to one control; simulate
10 s at 400 Hz (RK4, blade pitches applied directly as in the linearisation, rotor speed held:
the thesis profile); record the 15 inputs (truth a1, b1) and the 8 outputs (the state
derivatives u_dot ... b1_dot) and decimate them to 50 Hz with :class:`.Decimator`.

* ``ideal``: calm air, no sensor noise.
* ``turbulence``: light Dryden turbulence (MIL-F-8785C low altitude, W20 = 15 kt, h = 50 m,
  ``sitl.environment.dryden``; the linear gusts, the rotary gusts are not applied) plus 5 %
  uniform multiplicative sensor noise on the measured signals (the 10 states and the 8
  outputs), drawn independently at every 400 Hz sensor sample, i.e. before the anti-alias
  decimation as on the aircraft; the controls are the autopilot's own commands and carry no
  noise. The spec leaves open what the 5 % multiplies (§7.3 item 10). Default
  ``noise_mode="perturbation"``: 5 % of the signal's excursion from its trim value,
  ``y_trim + (y - y_trim)(1 + e)`` -- the noise-to-signal ratio of the identification
  literature. ``"absolute"``: ``y (1 + e)`` (spec §1.9 [PROP]), which at 20 m/s puts +-1 m/s of
  noise on u and +-0.017 rad on theta, twenty times the 3211's response.

Velocities: the recorded u, v, w are the air-relative body velocities (``velocity="air"``, as
air-data sensors measure them; the derivatives X_u, Z_w, L_v ... are derivatives with respect
to them), so the gusts act as extra excitation instead of an unmeasured disturbance; in calm
air they equal the inertial velocities. ``velocity="inertial"`` records the inertial ones.

Yaw gyro: the bare model's yaw/sideslip mode is unstable (+0.62 1/s in hover; in forward
flight our thesis-profile linearisation has a directional divergence of +4.0 1/s at 10 m/s
and +5.5 1/s at 20 m/s, N_v = -1.19 at 20 m/s against Appendix A's -0.054), so the thesis flew
with its yaw gyro and so do we: a heading-hold gyro on the pedal,
``delta_ped = delta_ped_trim + 3211 - K_psi psi - K_r r``, gains from the reference N_r, N_dr
for a yaw loop of 8 rad/s natural frequency and damping 0.8 (slowest remaining instability
<= 0.32 1/s over the 10 s run), is part of the plant in every run; ``delta_ped`` is recorded
as applied (gyro included).

Scoring (spec §3.5): over all 501 steps, ``n95 = #{|p - p_ref| <= 0.05 |p_ref|}``, ``n60`` with
0.40; the reference is the thesis-profile linearisation at the same trim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .decimate import Decimator
from .excitation import multistep_3211
from .online import IdentifierConfig, OnlineIdentifier
from .reference import condition_speed, reference_derivatives
from .signals import CONTROL_NAMES, DERIVATIVES, INPUT_NAMES, OUTPUT_NAMES

CONDITIONS = ("hover", "fwd10", "fwd20")
CASES = ("ideal", "turbulence")
#: the outputs each control's run identifies (spec §1.7, the code's meas_ch)
RUN_OUTPUTS = {
    "delta_lon": ("u_dot", "q_dot", "a1_dot"),
    "delta_lat": ("v_dot", "p_dot", "b1_dot"),
    "delta_col": ("w_dot", "q_dot"),
    "delta_ped": ("r_dot",),
    "delta_t": ("r_dot",),
}
YAW_WN_RAD_S = 8.0
YAW_ZETA = 0.8
_STATE_IDX = (0, 1, 2, 6, 7, 8, 3, 4, 12, 13)  # u v w p q r phi theta a1 b1 in the 29-state vector
_DERIV_IDX = (0, 1, 2, 6, 7, 8, 12, 13)  # u_dot ... b1_dot
#: columns of the recorded row that are measurements (the 10 states and the 8 outputs)
_MEASURED = np.r_[0:10, 15:23]


@dataclass(frozen=True)
class ExperimentSettings:
    """The experiment's knobs (defaults: spec §1.7, §1.9, §7.1)."""

    duration_s: float = 10.0
    amplitude_rad: float = 4e-4
    unit_s: float = 1.0
    start_s: float = 0.5
    fs_sim_hz: float = 400.0
    factor: int = 8
    noise_frac: float = 0.05
    #: "perturbation": y_trim + (y - y_trim)(1 + e); "absolute": y (1 + e); e ~ U(-noise_frac, noise_frac)
    noise_mode: str = "perturbation"
    turbulence: str = "light"
    altitude_m: float = 50.0
    profile: str = "thesis"
    #: recorded u, v, w: "air" (air-relative, what air-data sensors measure) or "inertial"
    velocity: str = "air"


@dataclass(frozen=True)
class RunData:
    """One recorded run at 50 Hz: t (n), inputs U (n x 15), outputs Y (n x 8)."""

    condition: str
    case: str
    control: str
    seed: int
    t_s: np.ndarray
    U: np.ndarray
    Y: np.ndarray


def simulate_run(condition: str, case: str, control: str, seed: int = 0,
                 settings: ExperimentSettings = ExperimentSettings()) -> RunData:
    """Simulate one single-axis 3211 run (see module docstring)."""
    from sitl.environment.dryden import DrydenTurbulence
    from sitl.model.integrator import rk4_step
    from sitl.model.options import profile
    from sitl.model.params import XCELL_60
    from sitl.model.trim import trim
    from sitl.model.xcell import XCellModel

    if case not in CASES:
        raise ValueError(f"unknown case {case!r}; choose one of {CASES}")
    if control not in CONTROL_NAMES:
        raise ValueError(f"unknown control {control!r}; choose one of {CONTROL_NAMES}")
    speed = condition_speed(condition)
    opts = profile(settings.profile)
    tr = trim(opts, speed, altitude_m=settings.altitude_m)
    model = XCellModel(XCELL_60, opts, actuators="direct")
    rhs = model.rhs
    ref = reference_derivatives(settings.profile, speed)
    k_psi = YAW_WN_RAD_S ** 2 / ref["N_dr"]
    k_r = (2.0 * YAW_ZETA * YAW_WN_RAD_S + ref["N_r"]) / ref["N_dr"]
    h = 1.0 / settings.fs_sim_hz
    n_sim = int(round(settings.duration_s * settings.fs_sim_hz)) + 1
    ci = CONTROL_NAMES.index(control)
    cmd0 = list(tr.controls)
    x = list(tr.state)
    turb = None
    rng = np.random.default_rng(seed)
    if case == "turbulence":
        turb = DrydenTurbulence(settings.turbulence, dt_s=h, seed=rng, alt_m=settings.altitude_m,
                                airspeed_m_s=max(speed, 0.5))
    dec = Decimator(settings.factor, settings.fs_sim_hz)
    exc = multistep_3211(np.arange(n_sim) * h, settings.amplitude_rad, settings.unit_s, settings.start_s)
    noisy = case == "turbulence" and settings.noise_frac > 0.0
    row0 = None
    a = settings.noise_frac
    ts, us, ys = [], [], []
    wind = (0.0, 0.0, 0.0)
    gust = np.zeros(3)
    for k in range(n_sim):
        if turb is not None:
            ug, vg, wg = turb.step(max(math.hypot(x[0], x[1]), 0.5), settings.altitude_m)
            wind = _body_to_ned(x[3], x[4], x[5], ug, vg, wg)
            gust = np.array((ug, vg, wg))
        cmd = list(cmd0)
        cmd[ci] += float(exc[k])
        cmd[3] += -k_psi * x[5] - k_r * x[8]
        dx = rhs(x, cmd, wind)
        row = np.array([x[i] for i in _STATE_IDX] + cmd + [dx[i] for i in _DERIV_IDX])
        if settings.velocity == "air":
            row[0:3] -= gust
        if noisy:
            e = rng.uniform(-a, a, size=_MEASURED.size)
            if settings.noise_mode == "absolute":
                row[_MEASURED] *= 1.0 + e
            else:
                if row0 is None:
                    row0 = row[_MEASURED].copy()
                row[_MEASURED] += e * (row[_MEASURED] - row0)
        out = dec.push(row)
        if out is not None:
            ts.append(k * h)
            us.append(out[:15])
            ys.append(out[15:])
        x = rk4_step(rhs, x, cmd, wind, h)
    U, Y = np.array(us), np.array(ys)
    return RunData(condition, case, control, seed, np.array(ts), U, Y)


def _body_to_ned(phi, theta, psi, ub, vb, wb):
    """Body-axis vector -> NED (transpose of L_BI, 3-2-1 Euler angles)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    n = ct * cp * ub + (sf * st * cp - cf * sp) * vb + (cf * st * cp + sf * sp) * wb
    e = ct * sp * ub + (sf * st * sp + cf * cp) * vb + (cf * st * sp - sf * cp) * wb
    d = -st * ub + sf * ct * vb + cf * ct * wb
    return (n, e, d)


@dataclass
class History:
    """Per-step estimate history of one derivative: value, ci95, status (n steps)."""

    t_s: np.ndarray
    value: np.ndarray
    ci95: np.ndarray
    status: list[str]
    n_neurons: np.ndarray


def identify_run(run: RunData, cfg: IdentifierConfig) -> dict[str, History]:
    """Feed the run to an :class:`OnlineIdentifier` (only the outputs this run excites) and
    return the history of every derivative of those outputs."""
    cfg = cfg.but(outputs=RUN_OUTPUTS[run.control])
    ident = OnlineIdentifier(cfg)
    names = [d.name for d in ident.derivatives]
    vals = {n: [] for n in names}
    cis = {n: [] for n in names}
    sts = {n: [] for n in names}
    nns = {n: [] for n in names}
    for k in range(run.t_s.size):
        ident.add_sample(run.t_s[k], run.U[k], run.Y[k])
        tab = ident.update()
        for n in names:
            e = tab[n]
            vals[n].append(e.value)
            cis[n].append(e.ci95)
            sts[n].append(e.status)
            nns[n].append(e.n_neurons)
    return {n: History(run.t_s, np.array(vals[n]), np.array(cis[n]), sts[n], np.array(nns[n])) for n in names}


def score(values: np.ndarray, reference: float) -> tuple[int, int]:
    """(n95, n60): steps within 5 % and 40 % of the reference (spec §3.5; 0 for a 0 reference)."""
    v = np.asarray(values, dtype=float)
    if reference == 0.0 or not math.isfinite(reference):
        return 0, 0
    err = np.abs(v - reference)
    ok = np.isfinite(err)
    return int(np.sum(ok & (err <= 0.05 * abs(reference)))), int(np.sum(ok & (err <= 0.40 * abs(reference))))


def derivatives_for(condition: str) -> list:
    return [d for d in DERIVATIVES if condition in d.conditions]


def run_condition(condition: str, case: str, method: str, window: int, seed: int = 0,
                  settings: ExperimentSettings = ExperimentSettings(),
                  runs: dict[str, RunData] | None = None, cfg: IdentifierConfig | None = None,
                  keep_history: bool = False) -> dict:
    """The CLI's one JSON object for (condition, case, method, window): every derivative of the
    condition's tables scored from the run that excites its input. ``runs`` reuses simulated
    runs (keyed by control); ``keep_history`` adds ``"_history"`` (History per derivative)."""
    cfg = (cfg or IdentifierConfig()).but(method=method, window=window)
    ref = reference_derivatives(settings.profile, condition_speed(condition))
    wanted = derivatives_for(condition)
    runs = runs if runs is not None else {}
    out = {"condition": condition, "case": case, "method": method, "window": window, "seed": seed,
           "derivatives": {}}
    hist_all = {}
    for control in CONTROL_NAMES:
        ds = [d for d in wanted if d.excitation == control]
        if not ds:
            continue
        run = runs.get(control)
        if run is None:
            run = runs[control] = simulate_run(condition, case, control, seed, settings)
        hist = identify_run(run, cfg)
        for d in ds:
            hh = hist[d.name]
            n95, n60 = score(hh.value, ref[d.name])
            fin = hh.value[-1]
            out["derivatives"][d.name] = {
                "reference": ref[d.name], "final": float(fin) if math.isfinite(fin) else None,
                "n95": n95, "n60": n60, "n_steps": int(hh.value.size)}
            hist_all[d.name] = hh
    out["derivatives"] = {d.name: out["derivatives"][d.name] for d in wanted}
    if keep_history:
        out["_history"] = hist_all
    return out


__all__ = ["CASES", "CONDITIONS", "INPUT_NAMES", "OUTPUT_NAMES", "ExperimentSettings", "RunData", "History",
           "simulate_run", "identify_run", "score", "run_condition"]
