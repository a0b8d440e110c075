"""The compiled airframe, ground contact and RK4 step agree with the Python reference.

``sitl.model._xcell_c`` is a transcription of the Python airframe (``sitl.model.xcell``), the
skid contact (``sitl.world.ground``) and ``Stepper.step``. Each comparison runs the compiled and
the Python implementation on the same sequence of inputs (the inflow solvers' warm start is
history, so both see the same history) and asks for agreement to 1e-11 relative + 1e-12
absolute on every derivative and every ``out`` entry (1e-9 on 10 s simulations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from sitl.model import fast, inflow, main_rotor
from sitl.model.faults import ActuatorFault, PhysicsFaults
from sitl.model.options import PHYSICAL, THESIS, ModelOptions
from sitl.model.simulate import Stepper, _build_step
from sitl.model.state import N_STATES, OMEGA, OMEGA_I, PSI, SERVO0, ZD
from sitl.model.trim import trim
from sitl.model.xcell import N_AIRFRAME, N_OUTPUTS, OUTPUT_NAMES, XCellModel
from sitl.world.ground import GroundContact

REL, ABS = 1e-11, 1e-12
needs_c = pytest.mark.skipif(not fast.extension_available(),
                             reason="sitl.model._xcell_c is not built (test_extension_is_built fails)")


@pytest.fixture(autouse=True)
def _compiled_path_allowed(monkeypatch):
    monkeypatch.delenv(fast.PURE_PYTHON_ENV, raising=False)


def _pair(**kw):
    return XCellModel(backend="c", **kw), XCellModel(backend="python", **kw)


def _assert_close(got, want, what, rel=REL, abs_=ABS):
    assert len(got) == len(want), what
    for i, (g, w) in enumerate(zip(got, want)):
        if math.isnan(w):
            assert math.isnan(g), (what, i)
            continue
        assert abs(g - w) <= rel * abs(w) + abs_, (what, i, g, w)


def _compare(mc, mp, cases, label):
    """Evaluate both airframes on each (x, d_lon, d_lat, d_col, d_ped, engine_cmd, wind)."""
    oc, op = [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS
    for k, (x, *u, wind) in enumerate(cases):
        dc = mc.airframe(x, *u, wind, oc)
        dp = mp.airframe(x, *u, wind, op)
        _assert_close(dc, dp, (label, k, "derivative"))
        for name, a, b in zip(OUTPUT_NAMES, oc, op):
            _assert_close([a], [b], (label, k, name))


# ----------------------------------------------------------------------------- random states

def _state(rng, kind):
    """A 17-state around the condition ``kind`` (SI units, rad)."""
    x = [0.0] * N_AIRFRAME
    x[0:3] = rng.normal(0.0, 1.0, 3)
    x[3:6] = rng.normal(0.0, 0.1, 3)
    x[5] = rng.uniform(-math.pi, math.pi)
    x[6:9] = rng.normal(0.0, 0.3, 3)
    x[9:12] = rng.normal(0.0, 20.0, 3)
    x[11] = -rng.uniform(1.0, 300.0)
    x[12:14] = rng.normal(0.0, 0.01, 2)
    x[14] = 167.0 + rng.normal(0.0, 5.0)
    x[15] = rng.normal(30.0, 5.0)
    x[16] = rng.normal(0.0, 0.1)
    if kind == "forward":
        x[0] = rng.uniform(0.0, 20.0)
        x[4] = -0.015 * x[0] + rng.normal(0.0, 0.02)
    elif kind == "climb_descent":
        x[0] = rng.uniform(0.0, 10.0)
        x[2] = rng.uniform(-8.0, 10.0)
    elif kind == "large_flapping":
        x[12:14] = rng.uniform(-0.3, 0.3, 2)
        x[6:9] = rng.normal(0.0, 2.0, 3)
    elif kind == "low_rotor_speed":
        x[14] = rng.uniform(0.0, 140.0)
    elif kind == "rotor_stopped":
        x[14] = float(rng.choice([0.0, -0.5, 4.99, 5.0]))
    elif kind == "vortex_ring":
        # descending through the own wake at a few m/s: Newton's slope vanishes or it cycles
        x[0:2] = rng.normal(0.0, 0.3, 2)
        x[2] = rng.uniform(2.0, 20.0)
        x[3:5] = rng.normal(0.0, 0.02, 2)
        x[14] = rng.uniform(110.0, 170.0)
    elif kind == "sideslip":
        # the tail rotor in its own vortex ring
        x[1] = rng.uniform(-15.0, 15.0)
        x[8] = rng.normal(0.0, 2.0)
    elif kind == "attitude_extremes":
        x[3] = rng.uniform(-math.pi, math.pi)
        x[4] = float(rng.choice([math.pi / 2, -math.pi / 2, rng.uniform(-1.5, 1.5)]))
    elif kind == "high_altitude":
        x[11] = -rng.uniform(8000.0, 14000.0)
    return [float(v) for v in x]


KINDS = ("hover", "forward", "climb_descent", "large_flapping", "low_rotor_speed", "rotor_stopped",
         "vortex_ring", "sideslip", "attitude_extremes", "high_altitude")


def _cases(seed, n_per_kind=30, kinds=KINDS):
    rng = np.random.default_rng(seed)
    out = []
    for kind in kinds:
        for _ in range(n_per_kind):
            x = _state(rng, kind)
            d = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.35),
                 rng.uniform(-0.5, 0.5))
            eng = float(rng.choice([0.0, 0.02, 0.5, 0.9, 1.0, 1.3]))
            wind = tuple(float(v) for v in rng.normal(0.0, 3.0, 3))
            out.append((x, *(float(v) for v in d), eng, wind))
    return out


OPTION_SETS = {
    "physical": PHYSICAL,
    "thesis": THESIS,
    "physical_variants": PHYSICAL.but(ct_max_mode="weight", fuselage_z="printed", rho_mode="fixed",
                                      tau_e_live_omega=False, pedal_offset_rad=0.05,
                                      omega_aero_min=2.0, engine_min_omega_fraction=0.5),
    "no_ct_limit_no_governor": PHYSICAL.but(ct_max_mode="none", governor=False, k_lambda="off",
                                            rotor_speed="fixed", omega_rdot_sign=1.0),
    "thesis_variants": THESIS.but(fuselage_xy="thesis_switch", fuselage_z="download",
                                  fuselage_vimr="inflow", rho_mode="isa", s_v=1.0),
}


@needs_c
@pytest.mark.parametrize("name", sorted(OPTION_SETS))
def test_compiled_airframe_matches_python_on_random_states(name):
    mc, mp = _pair(options=OPTION_SETS[name], origin_alt_m=120.0)
    assert (mc.backend, mp.backend) == ("c", "python")
    _compare(mc, mp, _cases(seed=sorted(OPTION_SETS).index(name)), name)


@needs_c
def test_random_states_reach_the_inflow_bisection_and_the_thrust_clip(monkeypatch):
    calls = {"bisect": 0, "clip": 0}
    bisect, clip = inflow._bisect, main_rotor._inflow_for_ct

    def counting_bisect(*a):
        calls["bisect"] += 1
        return bisect(*a)

    def counting_clip(*a):
        calls["clip"] += 1
        return clip(*a)

    monkeypatch.setattr(inflow, "_bisect", counting_bisect)
    monkeypatch.setattr(main_rotor, "_inflow_for_ct", counting_clip)
    mc, mp = _pair()
    _compare(mc, mp, _cases(seed=11, n_per_kind=40, kinds=("vortex_ring", "sideslip")),
             "inflow edges")
    assert calls["bisect"] > 0 and calls["clip"] > 0, calls


FAULTS = {
    "engine_power": PhysicsFaults(engine_power_factor=0.4),
    "engine_dead": PhysicsFaults(engine_power_factor=0.0),
    "tail_rotor": PhysicsFaults(tail_rotor_factor=0.3),
    "payload": PhysicsFaults(payload_kg=2.5, payload_pos_body_m=(0.12, -0.05, 0.2)),
    "cg_shift": PhysicsFaults(cg_offset_body_m=(0.04, 0.02, -0.03)),
    "all_at_once": PhysicsFaults(
        actuators=(ActuatorFault(effectiveness=0.5), ActuatorFault(bias_rad=0.01),
                   ActuatorFault(stuck_rad=0.05), ActuatorFault(rate_limit_rad_s=1.0)),
        engine_power_factor=0.7, tail_rotor_factor=0.6, payload_kg=1.0,
        payload_pos_body_m=(-0.1, 0.1, 0.15), cg_offset_body_m=(0.01, -0.02, 0.0)),
}


@needs_c
@pytest.mark.parametrize("name", sorted(FAULTS))
def test_compiled_airframe_matches_python_with_physics_faults(name):
    mc, mp = _pair(faults=FAULTS[name])
    assert (mc.backend, mp.backend) == ("c", "python")
    cases = list(_cases(seed=100 + sorted(FAULTS).index(name), n_per_kind=8))
    assert cases
    _compare(mc, mp, cases, name)


# ----------------------------------------------------------------------------- ground contact

def _ground_cases(rng, gc, mass_kg, n):
    """States around the parked vehicle; anchors set in place before each one: None, the foot
    itself, a small offset (friction holds) or a large one (friction saturated)."""
    z_rest = gc.resting_z_d(mass_kg)
    for k in range(n):
        x = [0.0] * N_AIRFRAME
        x[0:3] = rng.normal(0.0, 0.5, 3)
        x[3:5] = rng.normal(0.0, 0.15, 2)
        x[5] = rng.uniform(-math.pi, math.pi)
        x[6:9] = rng.normal(0.0, 0.5, 3)
        x[9:11] = rng.normal(0.0, 5.0, 2)
        x[11] = z_rest + rng.uniform(-0.05, 0.04)
        x[14] = rng.uniform(0.0, 170.0)
        x = [float(v) for v in x]
        mode = k % 4
        gc.update(x, 0.0)  # anchors at the feet in contact, None for the others
        anchors = gc.contact_spec()["anchors"]
        for i, a in enumerate(anchors):
            if mode == 0:
                anchors[i] = None
            elif a is not None and mode > 1:
                off = 0.002 if mode == 2 else 0.08  # 4 N vs 160 N of bristle force
                ang = rng.uniform(0.0, 2.0 * math.pi)
                anchors[i] = (a[0] + off * math.cos(ang), a[1] + off * math.sin(ang))
        d = tuple(float(v) for v in rng.uniform(-0.1, 0.1, 4))
        yield (x, *d, float(rng.choice([0.0, 1.0])), (0.0, 0.0, 0.0))


@needs_c
def test_compiled_contact_matches_python_with_feet_penetrating_and_anchors_live():
    gc = GroundContact()
    mc, mp = _pair(contact=gc.force)
    assert mc.backend == "c" and mc.airframe.has_contact
    rng = np.random.default_rng(7)
    oc, op = [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS
    loads = OUTPUT_NAMES.index("X")
    saturated = held = 0
    for k, (x, *u, wind) in enumerate(_ground_cases(rng, gc, mc.mass_kg, 240)):
        dc = mc.airframe(x, *u, wind, oc)
        dp = mp.airframe(x, *u, wind, op)
        _assert_close(dc, dp, ("contact", k))
        _assert_close(oc, op, ("contact out", k))
        # the contact alone (python reference): was friction at its limit at some foot?
        for i, (fn, ft) in enumerate(_foot_forces(gc, x)):
            if fn > 0.0 and gc.contact_spec()["anchors"][i] is not None:
                if ft >= gc.geometry.mu * fn * (1 - 1e-12):
                    saturated += 1
                else:
                    held += 1
        assert oc[loads:loads + 6] == op[loads:loads + 6]
    assert saturated > 20 and held > 20, (saturated, held)


def _foot_forces(gc, x):
    """(normal, tangential) force magnitude of each foot (N) from the Python contact alone."""
    geo = gc.geometry
    sf, cf, st, ct, sp, cp = (math.sin(x[3]), math.cos(x[3]), math.sin(x[4]), math.cos(x[4]),
                              math.sin(x[5]), math.cos(x[5]))
    out = []
    saved = list(gc.contact_spec()["anchors"])
    for i in range(len(geo.points_body_m)):
        one = GroundContact(replace(geo, points_body_m=(geo.points_body_m[i],)), gc.ground_d_m)
        one.contact_spec()["anchors"][0] = saved[i]
        f = one.force(x, sf, cf, st, ct, sp, cp)
        # body force back to NED: vertical part is the normal force, the rest is friction
        l13, l23, l33 = -st, sf * ct, cf * ct
        fd = l13 * f[0] + l23 * f[1] + l33 * f[2]
        ftot = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
        out.append((-fd, math.sqrt(max(ftot * ftot - fd * fd, 0.0))))
    return out


@needs_c
def test_compiled_contact_reads_the_anchor_list_at_every_call():
    gc = GroundContact()
    mc, mp = _pair(contact=gc.force)
    x = [0.0] * N_AIRFRAME
    x[ZD] = gc.resting_z_d(mc.mass_kg)
    x[9], x[10] = 1.0, -2.0
    args = (0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0))
    gc.update(x, 0.0)
    assert all(a is not None for a in gc.contact_spec()["anchors"])
    base = mc.airframe(x, *args)
    anchors = gc.contact_spec()["anchors"]
    for i, a in enumerate(anchors):
        anchors[i] = (a[0] + 0.003, a[1])  # the ground pulls the feet back north
    moved_c, moved_p = mc.airframe(x, *args), mp.airframe(x, *args)
    _assert_close(moved_c, moved_p, "moved anchors")
    assert moved_c[0] > base[0] + 0.1  # u_dot: pushed north (heading north)
    gc.reset()
    _assert_close(mc.airframe(x, *args), mp.airframe(x, *args), "after reset")


@needs_c
def test_compiled_contact_is_off_above_the_ground_and_for_lifting_feet():
    gc = GroundContact()
    mc, mp = _pair(contact=gc.force)
    z_rest = gc.resting_z_d(mc.mass_kg)
    cases = []
    for dz, w in ((-1.0, 0.0), (-0.012, 0.0), (0.0, -3.0), (0.005, -0.5), (0.02, 2.0)):
        x = [0.0] * N_AIRFRAME
        x[ZD], x[2], x[OMEGA] = z_rest + dz, w, 100.0
        cases.append((x, 0.0, 0.0, 0.05, 0.0, 1.0, (0.0, 0.0, 0.0)))
    assert (mc.backend, mp.backend) == ("c", "python")
    _compare(mc, mp, cases, "liftoff")
    # the first case is 1 m up: the loads are those of the model without any contact
    x, *u, wind = cases[0]
    with_contact, free = [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS
    mc.airframe(x, *u, wind, with_contact)
    XCellModel(backend="c").airframe(x, *u, wind, free)
    i = OUTPUT_NAMES.index("X")
    _assert_close(with_contact[i:i + 6], free[i:i + 6], "no contact 1 m up")


# ----------------------------------------------------------------------------- stepping

def _max_rel_diff(a, b):
    return max(abs(p - q) / (1.0 + abs(q)) for p, q in zip(a, b))


@needs_c
def test_ten_seconds_of_hover_trim_agree_compiled_vs_python():
    tr = trim(PHYSICAL, 0.0)
    sc, sp = Stepper(XCellModel(backend="c")), Stepper(XCellModel(backend="python"))
    assert (sc.backend, sp.backend) == ("c", "python")
    xc = xp = list(tr.state)
    oc, op = [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS
    worst = 0.0
    for k in range(4000):
        d = 0.01 * math.sin(2.0 * math.pi * k / 800.0)
        cmd = (tr.controls[0] + d, tr.controls[1] - d, tr.controls[2] + 0.5 * d, tr.controls[3], 1.0)
        wind = (1.5, -0.5 + d, 0.2)
        k1c, k1p = sc.derivative(xc, 1.0, wind, oc), sp.derivative(xp, 1.0, wind, op)
        xc = sc.step(xc, cmd, wind, None, k1c)
        xp = sp.step(xp, cmd, wind, None, k1p)
        worst = max(worst, _max_rel_diff(xc, xp), _max_rel_diff(oc, op))
    assert len(xc) == N_STATES
    assert worst <= 1e-9, worst
    # it flew (the wind and the inputs moved it off the trim), the governor held the rotor speed
    assert all(math.isfinite(v) for v in xc) and abs(xc[ZD] - tr.state[ZD]) > 0.5
    assert abs(xc[OMEGA] - 167.0) < 5.0


@needs_c
def test_ten_seconds_parked_on_the_ground_agree_compiled_vs_python():
    """Engine start, rotor run-up and stick stirring on the ground: contact forces, anchors
    dragged along and held, liftoff never reached."""
    runs = []
    for backend in ("c", "python"):
        gc = GroundContact()
        model = XCellModel(backend=backend, contact=gc.force)
        stepper = Stepper(model)
        x = [0.0] * N_STATES
        x[ZD] = gc.resting_z_d(model.mass_kg)
        x[PSI] = 0.3
        xs = []
        for k in range(4000):
            t = k * 0.0025
            s = math.sin(2.0 * math.pi * t / 1.5)
            cmd = (0.08 * s, -0.08 * s, 0.02, 0.3 * s, 1.0 if t > 0.5 else 0.0)
            x = stepper.step(x, cmd, (2.0, 1.0, 0.0))
            gc.update(x, t)
            xs.append(x)
        runs.append((xs, list(gc.contact_spec()["anchors"]), gc.on_ground, gc.events))
    (xs_c, anc_c, on_c, ev_c), (xs_p, anc_p, on_p, ev_p) = runs
    assert max(_max_rel_diff(a, b) for a, b in zip(xs_c, xs_p)) <= 1e-9
    assert on_c and on_p and ev_c == ev_p
    for a, b in zip(anc_c, anc_p):
        assert a is not None and b is not None
        _assert_close(a, b, "anchors", rel=1e-9, abs_=1e-9)
    assert xs_c[-1][OMEGA] > 100.0  # the rotor did spin up


@needs_c
@pytest.mark.parametrize("faulted", [False, True])
def test_compiled_step_matches_the_python_step_over_the_same_airframe(faulted):
    """Servo update (limits, rate limits, stuck, bias, effectiveness) and the yaw gyro."""
    opts = PHYSICAL.but(gyro_kp=0.05, gyro_ki=0.02, gyro_kd=0.001, tail_lead_lag=False)
    faults = FAULTS["all_at_once"] if faulted else PhysicsFaults()
    model = XCellModel(options=opts, faults=faults, backend="c")
    c_step, consts = _build_step(model, 0.0025, opts.gyro_kp, opts.gyro_ki, opts.gyro_kd, opts.s_tr)
    py_step, _ = _build_step(model, 0.0025, opts.gyro_kp, opts.gyro_ki, opts.gyro_kd, opts.s_tr,
                             compiled=False)
    assert hasattr(c_step, "derivative") and not hasattr(py_step, "derivative")
    tr = trim(PHYSICAL, 5.0)
    xc = xp = list(tr.state)
    oc, op = [0.0] * N_OUTPUTS, [0.0] * N_OUTPUTS
    for k in range(400):
        big = 0.3 if (k // 50) % 2 else -0.3  # bang-bang: hits rate and position limits
        cmd = (big, -big, 0.1 + 0.5 * big, 2.0 * big, 1.0)
        xc = c_step(xc, cmd, (0.0, 2.0, 0.0), oc)
        xp = py_step(xp, cmd, (0.0, 2.0, 0.0), op)
        _assert_close(xc, xp, ("step", k))
        _assert_close(oc, op, ("step out", k))
    if faulted:
        assert xc[SERVO0 + 7] == 0.05  # the stuck collective stayed put


# ----------------------------------------------------------------------------- interface

def test_extension_is_built():
    assert fast.extension_available(), (
        "sitl.model._xcell_c is not importable: build it with `pip install -e .` (needs a C "
        "compiler); the model falls back to the Python implementation")


@needs_c
def test_auto_backend_is_compiled_and_survives_rebuilds():
    gc = GroundContact()
    model = XCellModel(contact=gc.force)
    assert model.backend == "c" and Stepper(model).backend == "c"
    faulted = model.rebuilt(faults=FAULTS["payload"])
    assert faulted.backend == "c" and faulted.airframe.has_contact
    assert XCellModel(backend="python").rebuilt(faults=FAULTS["payload"]).backend == "python"


@needs_c
def test_sitl_airframe_flies_the_compiled_model():
    from sitl.world.airframe import SimulatedAirframe

    af = SimulatedAirframe()
    assert af.model.backend == "c" and af.stepper.backend == "c"
    x0 = list(af.x)
    for _ in range(10):
        af.sense()
        af.advance((0.0, 0.0, -1.0, 0.0, 0.0), armed=False)
    assert af.ground.on_ground and abs(af.x[ZD] - x0[ZD]) < 1e-3


def test_pure_python_environment_variable_forces_the_reference(monkeypatch):
    monkeypatch.setenv(fast.PURE_PYTHON_ENV, "1")
    model = XCellModel()
    assert model.backend == "python" and Stepper(model).backend == "python"
    assert fast.build_c_airframe(model.params, model.options, model.faults) is None
    with pytest.raises(fast.BackendUnavailableError, match=fast.PURE_PYTHON_ENV):
        XCellModel(backend="c")


def test_python_backend_is_the_reference_closure():
    model = XCellModel(backend="python")
    assert model.backend == "python" and not fast.is_c_airframe(model.airframe)
    with pytest.raises(ValueError, match="backend"):
        XCellModel(backend="fortran")


@dataclass(frozen=True)
class _FutureOptions(ModelOptions):
    """A flag the compiled airframe does not know about."""

    blade_twist_rad: float = 0.0


@needs_c
@pytest.mark.parametrize("options, needle", [
    (PHYSICAL.but(fuselage_z="upwash"), "fuselage_z"),
    (PHYSICAL.but(ct_max_mode="blade_stall"), "ct_max_mode"),
    (_FutureOptions(), "blade_twist_rad"),
])
def test_unsupported_options_fall_back_under_auto_and_raise_under_c(options, needle):
    assert XCellModel(options=options).backend == "python"
    with pytest.raises(fast.BackendUnavailableError, match=needle):
        XCellModel(options=options, backend="c")


@needs_c
def test_a_contact_that_is_not_the_ground_model_falls_back_or_raises():
    def spring(x, sf, cf, st, ct, sp, cp):
        return 0.0, 0.0, 10.0 * x[11], 0.0, 0.0, 0.0

    assert XCellModel(contact=spring).backend == "python"
    with pytest.raises(fast.BackendUnavailableError, match="contact"):
        XCellModel(contact=spring, backend="c")


@needs_c
def test_call_conventions_match_the_python_airframe():
    mc, mp = _pair()
    x, *u, wind = _cases(seed=3, n_per_kind=1, kinds=("hover",))[0]
    want_out = [0.0] * N_OUTPUTS
    want = mp.airframe(x, *u, wind, want_out)
    # numpy state, keyword out, a short list and a numpy array as out (out[:] = ... semantics)
    short = [0.0] * 3
    got = mc.airframe(np.array(x), *u, wind, out=short)
    _assert_close(got, want, "numpy x")
    _assert_close(short, want_out, "resized out")
    arr = np.zeros(N_OUTPUTS)
    mc.airframe(x, *u, np.array(wind), arr)
    _assert_close(list(arr), want_out, "numpy out")
    assert isinstance(got, list) and len(got) == N_AIRFRAME
    with pytest.raises(ValueError):
        mc.airframe(x[:10], *u, wind)
    with pytest.raises(ValueError):
        mc.airframe(x, *u, (0.0, 0.0))
    with pytest.raises(TypeError):
        mc.airframe(x, *u)


@needs_c
def test_scalar_exceptions_are_the_python_ones():
    x = [0.0] * N_AIRFRAME
    x[ZD] = -10.0
    bad_angle = list(x)
    bad_angle[3] = math.inf
    no_floor = PHYSICAL.but(engine_min_omega_fraction=0.0)  # torque = P / Omega at Omega = 0
    x_gov = list(x)
    x_gov[OMEGA_I] = 50.0
    for opts, state, exc in ((PHYSICAL, bad_angle, ValueError), (no_floor, x_gov, ZeroDivisionError)):
        for model in _pair(options=opts):
            with pytest.raises(exc):
                model.airframe(state, 0.0, 0.0, 0.0, 0.0, 1.0, (0.0, 0.0, 0.0))
