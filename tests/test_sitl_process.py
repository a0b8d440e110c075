"""Process-level tests of ``xcell-sitl`` (issue "SITL process", item 9): real processes, real sockets.

Every SITL runs as a subprocess on its own instance number in 20..60 (``tests/conftest.py``),
with its truth log in a temporary directory, driven by the minimal lockstep client of
``tests/hil_client.py`` that knows only the contract (ARCHITECTURE §3-§4). The tests wait on
SIM time (with wall-clock timeouts) and never assert wall timings. ``--speedup 0`` everywhere
except where pacing is the point.

The fault effects at the airframe level are in ``tests/test_sitl_airframe.py``; the Dryden
spectra and the sensor models on their own are unit-tested elsewhere.
"""

from __future__ import annotations

import math
import random
import re
import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sitl.common.hil.codec import (
    DIALECT,
    HilEncoder,
    HilSensorSample,
    autopilot_encoder,
    autopilot_identity,
)
from sitl.model.options import PHYSICAL
from sitl.model.params import XCELL_60
from sitl.model.trim import trim
from sitl.scenario import fault_bit_legend
from sitl.sensors import GpsConfig, ImuConfig
from sitl.truthlog import load_truth
from sitl.world.ground import GroundContact, SkidGeometry
from tests.hil_client import PARKED_CONTROLS, LockstepClient

REPO = Path(__file__).resolve().parents[1]

IMU = ImuConfig()
GPS = GpsConfig()
STEP_US = round(1e6 / IMU.rate_hz)  # HIL_SENSOR period: one physics step
GPS_PERIOD_US = round(1e6 / GPS.rate_hz)

LIMITS = PHYSICAL.limits.ranges()
HOVER = trim(PHYSICAL, 0.0)


def usec(t_s: float) -> int:
    return round(t_s * 1e6)


def hil_command(channel: int, pitch_rad: float) -> float:
    """The HIL command (-1..1) that maps to this blade pitch (ActuatorLimits mapping)."""
    lo, hi = LIMITS[channel]
    return 2.0 * (pitch_rad - lo) / (hi - lo) - 1.0


#: hover trim as HIL controls: 4 servo channels and the governor setpoint
HOVER_HIL = tuple(hil_command(ch, HOVER.controls[ch]) for ch in range(4)) + (HOVER.engine_command,)


def excitation(t_usec: int) -> tuple[float, ...]:
    """A deterministic actuator stream (a function of the sample's time only): small sinusoids on
    the cyclic and the pedal, collective rising from its minimum, engine spooling up."""
    t = t_usec * 1e-6
    return (0.2 * math.sin(2.0 * math.pi * 1.3 * t), 0.15 * math.sin(2.0 * math.pi * 0.7 * t + 1.0),
            -1.0 + 0.4 * min(1.0, t), 0.3 * math.sin(2.0 * math.pi * 0.4 * t), min(1.0, 2.0 * t))


def raw_bytes(records: np.ndarray) -> np.ndarray:
    """The truth records as raw bytes (bit-exact comparison, NaN-safe)."""
    return np.ascontiguousarray(records).view(np.uint8)


def sensor_stream(client: LockstepClient) -> list[tuple]:
    return [tuple(s[:16]) for s in client.sensors]


def new_stderr(run, start: int) -> list[str]:
    return run.stderr_lines[start:]


# --- 1, 4, 5: one parked run of 60 s of sim time ------------------------------------------------

PARKED_T_S = 60.0
PARKED_TRUTH_RATE_HZ = 80.0  # not the default 50 Hz


@pytest.fixture(scope="module")
def parked(start_module_sitl):
    """60 s of sim time parked, rotor stopped, disarmed, seed 11, truth at 80 Hz."""
    run = start_module_sitl("--truth-rate", f"{PARKED_TRUTH_RATE_HZ:g}", seed=11)
    client = LockstepClient(run.instance)
    try:
        t_end = client.fly(usec(PARKED_T_S), lambda t: PARKED_CONTROLS, False, wall_timeout_s=120)
        client.listen(0.2)  # the GPS and truth frames of the held step
        status = run.status()
        summary = run.stop()
    finally:
        client.close()
    header, rec = load_truth(run.truth_path)
    return SimpleNamespace(run=run, client=client, t_end=t_end, status=status, summary=summary,
                           header=header, rec=rec)


def test_hil_sensor_is_stamped_every_physics_step_of_sim_time(parked):
    stamps = [s.time_usec for s in parked.client.sensors]
    assert parked.t_end == usec(PARKED_T_S)
    assert stamps == list(range(0, parked.t_end + 1, STEP_US))


def test_hil_gps_arrives_every_gps_period_of_sim_time(parked):
    stamps = [g.time_usec for g in parked.client.gps]
    assert stamps == list(range(0, parked.t_end + 1, GPS_PERIOD_US))
    assert all(g.fix_type >= 3 for g in parked.client.gps)


def test_hil_state_quaternion_comes_at_the_configured_truth_rate(parked):
    every = round(IMU.rate_hz / PARKED_TRUTH_RATE_HZ)
    stamps = [q.time_usec for q in parked.client.truth]
    assert stamps == list(range(0, parked.t_end + 1, every * STEP_US))


def test_truth_log_has_one_record_per_step_and_the_summary_counts_them(parked):
    n = parked.t_end // STEP_US
    assert parked.header["n_records"] == n and parked.header["trailing_bytes"] == 0
    # record k: the state at t_k = k h and the controls applied over [t_k, t_k + h)
    assert np.array_equal(np.round(parked.rec["t_s"] * 1e6), np.arange(n) * STEP_US)
    assert parked.summary["steps"] == n and parked.summary["sim_s"] == pytest.approx(PARKED_T_S)
    assert parked.status["time_usec"] == parked.t_end and parked.status["on_ground"] is True


def test_parked_helicopter_with_the_rotor_stopped_does_not_move_for_60_s(parked):
    rec = parked.rec
    assert round(rec["t_s"][-1] * 1e6) + STEP_US == usec(PARKED_T_S)  # records cover [0, 60 s)
    for name in ("x_n", "y_e", "z_d"):
        assert np.max(np.abs(rec[name] - rec[name][0])) < 1e-6, name
    for name in ("phi", "theta", "psi"):
        assert np.max(np.abs(rec[name] - rec[name][0])) < 1e-6, name
    assert np.all(rec["omega"] == 0.0)
    assert np.all(rec["on_ground"] == 1.0)
    assert "liftoff" not in parked.run.stderr_text and not parked.summary["crashed"]


def _imu(parked) -> tuple[np.ndarray, np.ndarray]:
    s = np.array([(m.xgyro_rad_s, m.ygyro_rad_s, m.zgyro_rad_s, m.xacc_m_s2, m.yacc_m_s2, m.zacc_m_s2)
                  for m in parked.client.sensors])
    return s[:, :3], s[:, 3:]


def _expected_std(white_density: float, resolution: float, walk_density: float, t_s: float) -> float:
    """Per-sample spread of a parked IMU axis: white noise sampled at the IMU rate, quantisation
    (uniform, step^2/12) and the bias random walk seen around its mean over the run (sigma^2 T/6)."""
    white = white_density * math.sqrt(IMU.rate_hz)
    return math.sqrt(white ** 2 + resolution ** 2 / 12.0 + walk_density ** 2 * t_s / 6.0)


def test_parked_gyro_noise_matches_the_imu_config(parked):
    gyro, _ = _imu(parked)
    n = len(gyro)
    expect = _expected_std(IMU.gyro_noise_density_rad_s_rthz, IMU.gyro_resolution_rad_s,
                           IMU.gyro_bias_rw_rad_s_rts, PARKED_T_S)
    # the spread of a sample standard deviation is sigma / sqrt(2 n): allow 5 of them
    for axis, std in enumerate(gyro.std(axis=0)):
        assert abs(std - expect) < 5.0 * expect / math.sqrt(2 * n), (axis, std, expect)
    # parked: the mean is the bias, bounded by the turn-on bias and the walk over the run
    bound = 5.0 * (IMU.gyro_turn_on_bias_std_rad_s + IMU.gyro_bias_rw_rad_s_rts * math.sqrt(PARKED_T_S)
                   + expect / math.sqrt(n))
    assert np.all(np.abs(gyro.mean(axis=0)) < bound)


def test_parked_accelerometer_reads_minus_g_with_noise_as_configured(parked):
    _, acc = _imu(parked)
    n = len(acc)
    rec = parked.rec
    # truth: at rest on the ground the specific force is the ground's push, -g along body z
    g = XCELL_60.g
    for name, want in (("f_x", 0.0), ("f_y", 0.0), ("f_z", -g)):
        assert np.max(np.abs(rec[name] - want)) < 1e-6, name
    expect = _expected_std(IMU.accel_noise_density_m_s2_rthz, IMU.accel_resolution_m_s2,
                           IMU.accel_bias_rw_m_s2_rts, PARKED_T_S)
    for axis, std in enumerate(acc.std(axis=0)):
        assert abs(std - expect) < 5.0 * expect / math.sqrt(2 * n), (axis, std, expect)
    truth = np.array([0.0, 0.0, -g])
    bound = 5.0 * (IMU.accel_turn_on_bias_std_m_s2 + IMU.accel_scale_error_std * np.abs(truth)
                   + IMU.accel_bias_rw_m_s2_rts * math.sqrt(PARKED_T_S) + expect / math.sqrt(n))
    assert np.all(np.abs(acc.mean(axis=0) - truth) < bound)


# --- 2: sim time holds while the client is silent -----------------------------------------------

def test_sim_time_holds_while_the_client_is_silent_and_resumes_at_the_next_step(start_sitl):
    run = start_sitl()
    client = LockstepClient(run.instance)
    try:
        t1 = client.fly(usec(0.25))
        mark = len(run.stderr_lines)
        assert run.status()["time_usec"] == t1
        heard = client.listen(1.5)
        st = run.status()
        assert st["time_usec"] == t1 and st["steps"] == t1 // STEP_US
        resent = [m.time_usec for _, m in heard if isinstance(m, HilSensorSample)]
        assert len(resent) >= 2 and set(resent) == {t1}  # the same sample again, nothing newer
        notice = run.wait_stderr("waiting for the autopilot", timeout_s=5, start=mark)
        assert f"{t1 * 1e-6:.4f} s" in notice
        t2 = client.fly(t1 + usec(0.25))
        assert run.status()["time_usec"] == t2
        run.wait_stderr("autopilot answering", timeout_s=5, start=mark)
        summary = run.stop()
    finally:
        client.close()
    assert [s.time_usec for s in client.sensors] == list(range(0, t2 + 1, STEP_US))
    said = [ln for ln in new_stderr(run, mark) if "waiting for the autopilot" in ln]
    assert len(said) == 1, said
    assert summary["resends"] >= 2 and summary["steps"] == t2 // STEP_US


# --- 3: determinism -------------------------------------------------------------------------------

DET_T_S = 2.0
TURBULENT = """\
[wind]
speed = 2.0
direction = 200.0

[turbulence]
level = "light"
"""


@pytest.fixture(scope="module")
def turbulent_scenario(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scenario") / "turbulent.toml"
    p.write_text(TURBULENT)
    return p


def fly_excited(start, scenario: Path, seed: int, speedup: float, pause_at_s: float | None = None,
                during=None):
    """2 s of the excitation stream, armed; optionally a ~1 s silence at ``pause_at_s`` or a
    ``during(run, client)`` context (a thread that runs while the client flies)."""
    run = start("--scenario", str(scenario), speedup=speedup, seed=seed)
    client = LockstepClient(run.instance)
    try:
        ctx = during(run, client) if during is not None else None
        if ctx is not None:
            ctx.start()
        try:
            if pause_at_s is not None:
                client.fly(usec(pause_at_s), excitation, True)
                client.listen(1.0)
            t_end = client.fly(usec(DET_T_S), excitation, True, wall_timeout_s=60)
        finally:
            if ctx is not None:
                ctx.finish()
        status = run.status()
        summary = run.stop()
    finally:
        client.close()
    header, rec = load_truth(run.truth_path)
    return SimpleNamespace(run=run, client=client, t_end=t_end, status=status, summary=summary,
                           header=header, rec=rec)


@pytest.fixture(scope="module")
def reference(start_module_sitl, turbulent_scenario):
    """The clean lockstep run the others are compared with (seed 5, --speedup 0)."""
    return fly_excited(start_module_sitl, turbulent_scenario, seed=5, speedup=0.0)


def test_reference_run_is_not_trivial(reference):
    rec = reference.rec
    assert reference.header["n_records"] == usec(DET_T_S) // STEP_US
    assert rec["omega"][-1] > 10.0  # the rotor turns
    assert np.ptp(rec["wind_n_m_s"]) > 0.0 and np.ptp(rec["lon_pos"]) > 0.0  # turbulence, cyclic


def test_truth_log_is_bit_identical_at_speedup_0_and_1(start_sitl, reference, turbulent_scenario):
    paced = fly_excited(start_sitl, turbulent_scenario, seed=5, speedup=1.0)
    assert paced.summary["pacing"]["n"] >= paced.summary["steps"]  # every step was paced
    assert np.array_equal(raw_bytes(paced.rec), raw_bytes(reference.rec))
    assert sensor_stream(paced.client) == sensor_stream(reference.client)


def test_truth_log_is_bit_identical_with_a_pause_in_the_middle(start_sitl, reference, turbulent_scenario):
    paused = fly_excited(start_sitl, turbulent_scenario, seed=5, speedup=0.0, pause_at_s=1.0)
    assert paused.summary["resends"] >= 1  # it did hold
    assert np.array_equal(raw_bytes(paused.rec), raw_bytes(reference.rec))
    assert sensor_stream(paused.client) == sensor_stream(reference.client)


def test_a_different_seed_gives_different_sensor_noise_and_turbulence(start_sitl, reference, turbulent_scenario):
    other = fly_excited(start_sitl, turbulent_scenario, seed=6, speedup=0.0)
    assert len(other.rec) == len(reference.rec)
    a, b = sensor_stream(other.client), sensor_stream(reference.client)
    assert len(a) == len(b)
    assert sum(x[4] != y[4] for x, y in zip(a, b)) > 0.9 * len(a)  # gyro x noise differs
    assert not np.array_equal(other.rec["wind_n_m_s"], reference.rec["wind_n_m_s"])
    assert not np.array_equal(raw_bytes(other.rec), raw_bytes(reference.rec))


# --- 7: garbage and foreign MAVLink on the HIL port -------------------------------------------------

class Blaster:
    """A second socket that sprays the HIL port while the client flies: random bytes, truncated
    and bad-CRC frames, HEARTBEATs and HIL_ACTUATOR_CONTROLS from another system, controls from
    the right identity with stale or future stamps, foreign message types."""

    def __init__(self, run, client: LockstepClient, seed: int = 1234) -> None:
        self.addr = ("127.0.0.1", run.hil_port)
        self.client = client
        self.rng = random.Random(seed)
        self.right = autopilot_encoder(run.instance)
        sysid, compid = autopilot_identity(run.instance)
        self.other = HilEncoder(sysid + 100, compid)
        self.mav = DIALECT.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sock = None
        self.done = threading.Event()
        self.loops = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.thread.start()

    def finish(self) -> None:
        while self.loops < 20 and self.thread.is_alive():  # at least a few rounds, even if fast
            time.sleep(0.01)
        self.done.set()
        self.thread.join(5.0)
        self.sock.close()

    def _datagrams(self) -> list[bytes]:
        rng = self.rng
        last = self.client.answered_usec
        expected = last + STEP_US
        wild = (1.0, -1.0, 1.0, -1.0, 1.0)
        stale = rng.randrange(0, last - STEP_US + 1, STEP_US)
        good = self.right.hil_actuator_controls(expected, wild, True)
        bad_crc = good[:-1] + bytes([good[-1] ^ 0x5A])
        return [
            rng.randbytes(rng.randint(1, 280)),
            good[:rng.randint(1, len(good) - 1)],  # truncated
            bad_crc,
            self.other.heartbeat(),
            self.other.hil_actuator_controls(expected, wild, True),  # wrong system, right stamp
            self.right.hil_actuator_controls(stale, wild, True),  # an old step
            self.right.hil_actuator_controls(expected + 1000 * STEP_US, wild, True),  # ahead
            self.mav.attitude_encode(0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(self.mav),  # foreign type
            rng.randbytes(17) + self.other.heartbeat() + b"\xfd" + rng.randbytes(30),
        ]

    def _run(self) -> None:
        while not self.done.is_set() and self.client.answered_usec < 10 * STEP_US:
            time.sleep(0.001)
        while not self.done.is_set():
            for d in self._datagrams():
                self.sock.sendto(d, self.addr)
            self.loops += 1
            time.sleep(0.001)


def test_garbage_and_foreign_mavlink_do_not_disturb_the_run(start_sitl, reference, turbulent_scenario):
    holder = {}

    def during(run, client):
        holder["b"] = Blaster(run, client)
        return holder["b"]

    noisy = fly_excited(start_sitl, turbulent_scenario, seed=5, speedup=0.0, during=during)
    assert holder["b"].loops >= 20
    assert np.array_equal(raw_bytes(noisy.rec), raw_bytes(reference.rec))
    assert sensor_stream(noisy.client) == sensor_stream(reference.client)
    link = noisy.status["link"]
    for key in ("malformed", "bad_crc", "wrong_system", "stale", "ahead", "foreign"):
        assert link[key] > 0, (key, link)
    assert link["accepted"] == noisy.status["steps"] == usec(DET_T_S) // STEP_US


# --- 6: a fault commanded at run time -------------------------------------------------------------

def test_fault_commanded_over_the_control_socket_is_applied(start_sitl):
    run = start_sitl()
    client = LockstepClient(run.instance)
    spin = lambda t: (0.0, 0.0, -1.0, 0.0, 1.0)  # noqa: E731 - engine on, rotor on the ground
    try:
        t1 = client.fly(usec(0.5), spin, True)
        assert run.command("fault engine_power factor=3").startswith("error")  # out of range
        reply = run.command("fault engine_power factor=0.3")
        assert reply.startswith("ok fault"), reply
        client.fly(usec(0.8), spin, True)
        status = run.status()
        run.stop()
    finally:
        client.close()
    bit = 1 << fault_bit_legend()["engine_power"]
    assert status["faults"] == bit
    _, rec = load_truth(run.truth_path)
    t_us = np.round(rec["t_s"] * 1e6).astype(np.int64)
    mask = rec["faults_mask"]
    assert np.all(mask[t_us <= t1] == 0)
    first = t_us[mask != 0][0]
    assert t1 < first <= t1 + 2 * STEP_US  # from the next step on
    assert np.all(mask[t_us >= first] == bit)
    # the effect: below the engine's torque floor speed, torque per unit throttle is
    # P_max * power factor / floor speed, so it drops to the power factor
    floor = PHYSICAL.engine_min_omega_fraction * XCELL_60.omega_nom
    assert np.all(rec["omega"] < floor)
    thr = rec["throttle"]
    on = thr > 0.05
    before = rec["Q_e"][on & (t_us <= t1)] / thr[on & (t_us <= t1)]
    after = rec["Q_e"][on & (t_us > first)] / thr[on & (t_us > first)]
    assert len(before) > 10 and len(after) > 10
    assert np.allclose(before, XCELL_60.P_max / floor, rtol=1e-9)
    assert np.allclose(after, 0.3 * XCELL_60.P_max / floor, rtol=1e-9)


def test_truth_log_applied_inputs_include_actuator_faults(start_sitl):
    run = start_sitl()
    client = LockstepClient(run.instance)
    try:
        t1 = client.fly(usec(0.1))
        assert run.command("fault actuator_bias channel=lat bias=0.5").startswith("ok fault")
        client.fly(usec(0.2))
        run.stop()
    finally:
        client.close()
    _, rec = load_truth(run.truth_path)
    lo, hi = LIMITS[1]
    late = np.round(rec["t_s"] * 1e6) > t1 + 2 * STEP_US
    assert np.allclose(rec["delta_lat"][late], 0.5 * 0.5 * (hi - lo))


# --- 8: ground --------------------------------------------------------------------------------------

def test_spool_up_with_collective_down_keeps_it_on_the_ground(start_sitl):
    run = start_sitl()
    client = LockstepClient(run.instance)
    ramp = lambda t: (0.0, 0.0, -1.0, 0.0, min(1.0, t * 1e-6 / 8.0))  # noqa: E731
    try:
        client.fly(usec(10.0), ramp, True)
        summary = run.stop()
    finally:
        client.close()
    _, rec = load_truth(run.truth_path)
    assert rec["omega"][-1] > 0.9 * XCELL_60.omega_nom  # it did spool up
    assert np.all(rec["on_ground"] == 1.0)
    scale = GroundContact().static_deflection_m(XCELL_60.m, XCELL_60.g)  # ~1 cm of skid travel
    for name in ("x_n", "y_e"):
        assert np.max(np.abs(rec[name] - rec[name][0])) < scale, name
    assert np.min(rec["z_d"]) > rec["z_d"][0] - scale  # never rose
    assert "liftoff" not in run.stderr_text and not summary["crashed"]


def test_hard_landing_is_reported(start_sitl):
    """Spool up, lift off on the collective, cut engine and collective at 3 m: it falls and
    the SITL reports the hard landing (the rotor cannot be stopped in the air open loop)."""
    run = start_sitl()
    client = LockstepClient(run.instance)
    cut = {"at": None}
    lon, lat, col, ped, _ = HOVER_HIL

    def lift_and_drop(t_usec: int) -> tuple:
        if cut["at"] is None and client.truth and \
                client.truth[-1].alt_msl_m - client.truth[0].alt_msl_m >= 3.0:
            cut["at"] = t_usec
        if cut["at"] is not None:
            return (lon, lat, -1.0, ped, 0.0)
        return (lon, lat, -1.0 if t_usec < usec(2.5) else col + 0.3, ped, 1.0)

    try:
        client.fly(usec(8.0), lift_and_drop, lambda t: cut["at"] is None)
        line = run.wait_stderr("ground: hard_landing", timeout_s=5)
        status = run.status()
        summary = run.stop()
    finally:
        client.close()
    assert cut["at"] is not None
    speed = float(re.search(r"vertical speed ([-0-9.]+) m/s", line).group(1))
    assert speed > SkidGeometry().hard_landing_m_s
    assert "hard_landing" in [e[0] for e in status["events"]]
    assert summary["crashed"] is True


# --- 9: bad arguments ------------------------------------------------------------------------------

BROKEN_SCENARIOS = {
    "syntax.toml": ("[wind\nspeed = 2", "TOML syntax error"),
    "unknown_table.toml": ("[weather]\nrain = 1\n", "key 'weather'"),
    "bad_value.toml": ("[wind]\nspeed = -3.0\n", "key 'speed'"),
    "bad_fault.toml": ("[[fault]]\nt = 1.0\nkind = \"wing_loss\"\n", "key 'kind'"),
    "bad_sensor.toml": ("[sensors.imu]\ngyro_noise = 0.1\n", "not a setting of ImuConfig"),
    "not_utf8.toml": (b"[scenario]\nname = \"\xff\xfe\"\n", "cannot read"),
}

KNOWN_BUG = "xcell-sitl validates this argument too late: a traceback and exit status 1, not 2"
BAD_ARGS = [
    pytest.param(["--speedup", "-1"], "--speedup", id="negative-speedup"),
    pytest.param(["--instance", "999"], "--instance", id="instance-out-of-range"),
    pytest.param(["--home", "1,2"], "--home", id="home-too-short"),
    pytest.param(["--home", "a,b,c"], "--home", id="home-not-numbers"),
    pytest.param(["--seed", "x"], "--seed", id="seed-not-int"),
    pytest.param(["--bogus"], "unrecognized arguments", id="unknown-option"),
    pytest.param(["--scenario", "{tmp}/missing.toml"], "cannot read", id="scenario-missing"),
    pytest.param(["--scenario", "{tmp}"], "cannot read", id="scenario-is-a-directory"),
    *[pytest.param(["--scenario", f"{{tmp}}/{name}"], want, id=f"scenario-{name[:-5]}")
      for name, (_, want) in BROKEN_SCENARIOS.items()],
    pytest.param(["--speedup", "nan"], "--speedup", id="speedup-nan"),
    pytest.param(["--speedup", "inf"], "--speedup", id="speedup-inf"),
    pytest.param(["--truth-rate", "nan"], "--truth-rate", id="truth-rate-nan"),
    pytest.param(["--home", "95,0,0"], "--home", id="home-latitude-out-of-range"),
    pytest.param(["--home", "1,2,nan"], "--home", id="home-nan"),
    pytest.param(["--seed", "-1"], "--seed", id="seed-negative"),
    pytest.param(["--hil-port", "70000"], "port", id="hil-port-out-of-range"),
    pytest.param(["--log-dir", "{tmp}/syntax.toml/logs"], "--log-dir", id="log-dir-unusable"),
]


@pytest.fixture(scope="module")
def bad_arg_results(tmp_path_factory, run_sitl_cli_many):
    """Every BAD_ARGS case run once, concurrently (each one is a Python start-up)."""
    tmp = tmp_path_factory.mktemp("badargs")
    for name, (text, _) in BROKEN_SCENARIOS.items():
        (tmp / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    cases = {p.id: [a.replace("{tmp}", str(tmp)) for a in p.values[0]] for p in BAD_ARGS}
    # --duration 0: an argument the SITL wrongly accepts ends the run at once (exit 0)
    # (and no truth log, except where the log directory is the point)
    return run_sitl_cli_many(
        {k: ["--duration", "0", *([] if "--log-dir" in v else ["--no-truth-log"]), *v]
         for k, v in cases.items()}, cwd=tmp)


@pytest.mark.parametrize(("args", "hint"), BAD_ARGS)
def test_bad_arguments_exit_2_with_a_clear_message(request, bad_arg_results, args, hint):
    proc = bad_arg_results[request.node.callspec.id]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("xcell-sitl:") and hint in last, last
    assert proc.stdout == ""


def test_the_shipped_example_scenario_starts(run_sitl_cli_many, tmp_path):
    example = REPO / "sitl" / "scenarios" / "example.toml"
    proc = run_sitl_cli_many({"ex": ["--scenario", str(example), "--duration", "0", "--no-truth-log"]},
                             cwd=tmp_path)["ex"]
    assert proc.returncode == 0, proc.stderr

