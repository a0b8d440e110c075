"""One simulated X-Cell in its world: truth physics, ground, wind, faults and sensors.

No sockets, no clocks: :class:`SimulatedAirframe` advances on demand. The process loop
(:mod:`sitl.process`) asks it for the sensor readings at the current step (:meth:`sense`),
hands it the autopilot's controls (:meth:`advance`), and owns pacing and I/O.

Time is an integer count of 400 Hz steps; ``time_usec = step * 2500`` exactly, so sim time has
no rounding drift and every HIL message carries an exact stamp.

HIL controls (ARCHITECTURE §4) map to blade pitch linearly over the channel ranges of
:class:`sitl.model.options.ActuatorLimits` (-1 -> low end, +1 -> high end); channel 4 is the
governor setpoint as a fraction of Omega_nom (0 = engine off). While the autopilot reports
disarmed, the engine is off whatever channel 4 says.

Fuel (:mod:`sitl.world.fuel`, scenario ``[fuel]``): :attr:`SimulatedAirframe.fuel` is the tank;
each :meth:`~SimulatedAirframe.advance` burns fuel at the shaft power Q_e * Omega of the loads
:meth:`~SimulatedAirframe.sense` evaluated (no extra model evaluation). When the tank runs dry
the engine delivers no power (engine power factor 0) and ``fuel_exhausted_t_s`` is set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from operator import itemgetter

from sitl.common.frames import dcm_ned_to_body
from sitl.environment.dryden import DrydenIntensity, DrydenTurbulence
from sitl.environment.wind import WindField
from sitl.model.faults import ActuatorFault, PhysicsFaults
from sitl.model.options import PHYSICAL, ModelOptions
from sitl.model.simulate import Stepper
from sitl.model.state import N_STATES, OMEGA, PSI, SERVO0, ZD
from sitl.model.xcell import N_OUTPUTS, OUTPUT_NAMES, XCellModel
from sitl.scenario import (
    ActuatorBias,
    ActuatorLoss,
    ActuatorRateLimit,
    ActuatorStuck,
    CgShift,
    EnginePowerLoss,
    FuelLeak,
    GpsLoss,
    GyroBiasJump,
    PayloadChange,
    Scenario,
    TailRotorLoss,
)
from sitl.sensors import SensorSuite, SensorSuiteConfig
from sitl.world.fuel import FuelTank
from sitl.world.ground import GroundContact

STEP_US = 2500
STEP_S = STEP_US * 1e-6

#: default home (MIT's Briggs Field, Cambridge MA), heading north
DEFAULT_HOME = (42.3572, -71.0963, 5.0, 0.0)

_O_FX, _O_FY, _O_FZ = (OUTPUT_NAMES.index(k) for k in ("f_x", "f_y", "f_z"))
_O_LOADS = OUTPUT_NAMES.index("X")
_O_QE = OUTPUT_NAMES.index("Q_e")
#: truth-log extra columns: model outputs, then on_ground (0/1) and fuel_ml (ml in the tank)
TRUTH_EXTRAS = ("T_mr", "Q_mr", "Q_e", "throttle", "lambda0", "K_lambda", "f_x", "f_y", "f_z",
                "on_ground", "fuel_ml")
_EXTRA_IDX = tuple(OUTPUT_NAMES.index("delta_t" if k == "throttle" else k) for k in TRUTH_EXTRAS[:-2])
_extra_values = itemgetter(*_EXTRA_IDX)
_CLEAN_ACTUATORS = (ActuatorFault(),) * 4


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float = 0.0


class SimulatedAirframe:
    """The truth of one airframe (see module docstring)."""

    def __init__(self, scenario: Scenario | None = None, seed: int = 0,
                 home: Home | None = None, options: ModelOptions = PHYSICAL,
                 sensor_config: SensorSuiteConfig | None = None) -> None:
        self.scenario = scenario
        sc_home = scenario.home if scenario is not None else None
        if home is None:
            home = Home(*DEFAULT_HOME) if sc_home is None else Home(
                sc_home.lat_deg, sc_home.lon_deg, sc_home.alt_m, sc_home.heading_deg)
        self.home = home
        self.options = options
        self.ground = GroundContact()
        self._base = XCellModel(options=options, contact=self.ground.force, origin_alt_m=home.alt_m)
        self.model = self._base
        self.stepper = Stepper(self.model)
        self._acts_clean = self.model.faults.actuators == _CLEAN_ACTUATORS  # applied_cmd shortcut
        self.limits = options.limits.ranges()
        #: per channel (mid-range, half-span) in rad: -1..1 maps onto lo..hi
        self._channel_map = tuple((0.5 * (lo + hi), 0.5 * (hi - lo)) for lo, hi in self.limits)
        self.sensors = SensorSuite((home.lat_deg, home.lon_deg, home.alt_m),
                                   sensor_config or SensorSuiteConfig(), seed=seed)
        self.wind = self._make_turbulence(scenario, seed)
        self.faults = scenario.fault_schedule() if scenario is not None else None
        self.step_count = 0
        x = [0.0] * N_STATES
        x[ZD] = self.ground.resting_z_d(self.model.mass_kg, self.model.params.g)
        x[PSI] = math.radians(home.heading_deg)
        self.x = x
        self._out = [0.0] * N_OUTPUTS
        self._k1 = None
        self._k1_engine = None
        self._wind_ned = (0.0, 0.0, 0.0)
        self._engine_cmd = 0.0
        self._thr_fault = (1.0, 0.0, math.nan)  # effectiveness, bias, stuck (command units)
        self.last_cmd = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.last_events: list = []
        # fuel truth (sitl.world.fuel): burnt at the engine's shaft power Q_e * Omega once per
        # step in advance(); an empty tank stops the engine (engine power factor 0, as the
        # engine_power fault). The fuel's mass is not subtracted from the vehicle's.
        fc = scenario.fuel if scenario is not None else None
        self.fuel = FuelTank() if fc is None else FuelTank(
            fc.capacity_ml, fc.initial_ml, fc.bsfc_kg_per_kwh, fc.density_kg_per_l)
        self._fuel_power_factor = 1.0
        #: sim time (s) the tank ran dry; None while fuel is left
        self.fuel_exhausted_t_s: float | None = None
        if self.fuel.exhausted:
            self._fuel_ran_dry()

    # --- set-up -------------------------------------------------------------------------
    @staticmethod
    def _make_turbulence(scenario: Scenario | None, seed: int) -> WindField:
        """Dryden turbulence only (steady wind and gusts come from the scenario itself)."""
        t = scenario.turbulence if scenario is not None else None
        if t is None or t.level == "none":
            return WindField()
        if t.level == "custom":
            inten = DrydenIntensity.custom(t.sigma_u_m_s, t.sigma_v_m_s, t.sigma_w_m_s,
                                           t.length_u_m, t.length_v_m, t.length_w_m)
        else:
            inten = DrydenIntensity.preset(t.level)
        return WindField(turbulence=DrydenTurbulence(inten, STEP_S, seed=seed + 7919))

    # --- the loop's two calls ---------------------------------------------------------------
    @property
    def time_usec(self) -> int:
        return self.step_count * STEP_US

    @property
    def time_s(self) -> float:
        return self.step_count * STEP_US / 1e6

    def sense(self):
        """Sensor readings at the current step: (HilSensorSample, GpsFix or None).

        Also samples the wind held over the coming step and evaluates the loads at the current
        state (reused by :meth:`advance`)."""
        x = self.x
        t = self.time_s
        if self.faults is not None:
            self._apply_due_faults(t)
        wn, we, wd = self.scenario.wind_ned_m_s(t) if self.scenario is not None else (0.0, 0.0, 0.0)
        if self.wind.turbulence is not None:
            dcm = dcm_ned_to_body(x[3], x[4], x[5])
            agl = max(-x[ZD], 0.5)
            airspeed = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
            tn, te, td = self.wind.sample(t, dcm, airspeed, agl).ned
            wn, we, wd = wn + tn, we + te, wd + td
        self._wind_ned = (wn, we, wd)
        self._k1_engine = self._engine_cmd
        k1 = self._k1 = self.stepper.derivative(x, self._engine_cmd, self._wind_ned, self._out)
        o = self._out
        # NED velocity for the GPS: the navigation equations' rates (x_n, y_e, z_d dots)
        vn, ve, vd = k1[9], k1[10], k1[11]
        imu = self.sensors.imu_sample(t, x[6], x[7], x[8], o[_O_FX], o[_O_FY], o[_O_FZ],
                                      x[3], x[4], x[5], x[9], x[10], x[11], vn, ve, vd, x[OMEGA])
        gps = self.sensors.gps_sample(t) if self.sensors.gps_due(t) else None
        self._vel_ned = (vn, ve, vd)
        return imu, gps

    def advance(self, controls, armed: bool) -> None:
        """Step the physics by one 2.5 ms step with HIL ``controls`` (>= 5 values)."""
        cmd = self.command_from_controls(controls, armed)
        self.last_cmd = cmd
        k1 = self._k1 if self._k1_engine == cmd[4] else None
        power_w = self._out[_O_QE] * self.x[OMEGA]  # engine shaft power at t_k (from sense)
        self.x = self.stepper.step(self.x, cmd, self._wind_ned, None, k1)
        self._k1 = None
        self.step_count += 1
        self._engine_cmd = cmd[4]
        self.ground.update(self.x, self.time_s)
        if self.fuel.step(power_w, STEP_S):
            self._fuel_ran_dry()

    def command_from_controls(self, controls, armed: bool) -> tuple[float, ...]:
        """Servo commands (rad) and engine command from HIL controls."""
        (m0, k0), (m1, k1), (m2, k2), (m3, k3) = self._channel_map
        c0, c1, c2, c3, thr = controls[0], controls[1], controls[2], controls[3], controls[4]
        out = [m0 + k0 * (-1.0 if c0 < -1.0 else (1.0 if c0 > 1.0 else c0)),
               m1 + k1 * (-1.0 if c1 < -1.0 else (1.0 if c1 > 1.0 else c1)),
               m2 + k2 * (-1.0 if c2 < -1.0 else (1.0 if c2 > 1.0 else c2)),
               m3 + k3 * (-1.0 if c3 < -1.0 else (1.0 if c3 > 1.0 else c3))]
        eff, bias, stuck = self._thr_fault
        thr = stuck if stuck == stuck else eff * thr + bias
        thr = 0.0 if thr < 0.0 else (1.0 if thr > 1.0 else thr)
        out.append(thr if armed else 0.0)
        return tuple(out)

    # --- truth for logs and HIL_STATE_QUATERNION --------------------------------------------
    @property
    def wind_ned(self) -> tuple[float, float, float]:
        return self._wind_ned

    @property
    def velocity_ned(self) -> tuple[float, float, float]:
        return self._vel_ned

    def applied_cmd(self) -> tuple[float, ...]:
        """The servo commands after the actuator faults (effectiveness, bias, stuck: rad) and
        the engine command of the last step -- what the servos were driven with."""
        c = self.last_cmd
        if self._acts_clean:  # no actuator fault: what was commanded
            return c
        acts = self.model.faults.actuators
        out = []
        for ch in range(4):
            f = acts[ch]
            out.append(f.stuck_rad if f.stuck_rad == f.stuck_rad else f.effectiveness * c[ch] + f.bias_rad)
        out.append(c[4])
        return tuple(out)

    def loads(self) -> tuple[float, ...]:
        """X Y Z L M N (body, N and N m) at the current step (after :meth:`sense`)."""
        return tuple(self._out[_O_LOADS:_O_LOADS + 6])

    def extras(self) -> tuple[float, ...]:
        """The TRUTH_EXTRAS values (fuel_ml: what the tank holds after the step's burn)."""
        return _extra_values(self._out) + (1.0 if self.ground.on_ground else 0.0,
                                           self.fuel.remaining_ml)

    def faults_mask(self) -> int:
        return self.faults.active_mask() if self.faults is not None else 0

    # --- faults -------------------------------------------------------------------------------
    def command_fault(self, text_or_dict) -> str:
        """Add a fault at run time (``fault engine_power factor=0.5`` or a dict)."""
        if self.faults is None:
            from sitl.scenario import FaultSchedule
            self.faults = FaultSchedule()
        f = self.faults.add(text_or_dict)
        return getattr(f, "id", str(f))

    def _apply_due_faults(self, t: float) -> None:
        if self.faults is None:
            return
        prev = None if self.step_count == 0 else (self.step_count - 1) * STEP_US / 1e6
        events = self.faults.advance(prev, t)
        if not events:
            return
        self.last_events = events
        self._rebuild_from(self.faults.active())

    def _rebuild_from(self, active) -> None:
        acts = [ActuatorFault() for _ in range(4)]
        thr = [1.0, 0.0, math.nan]
        power = tail = 1.0
        payload_kg = 0.0
        payload_pos = (0.0, 0.0, 0.0)
        cg = [0.0, 0.0, 0.0]
        gps_ok = True
        gyro_bias = [0.0, 0.0, 0.0]
        leak_ml_s = 0.0
        for f in active:
            ch = getattr(f, "channel", None)
            if isinstance(f, ActuatorLoss):
                if ch == 4:
                    thr[0] = f.factor
                else:
                    acts[ch] = replace(acts[ch], effectiveness=f.factor)
            elif isinstance(f, ActuatorBias):
                if ch == 4:
                    thr[1] = f.bias
                else:
                    lo, hi = self.limits[ch]
                    acts[ch] = replace(acts[ch], bias_rad=f.bias * 0.5 * (hi - lo))
            elif isinstance(f, ActuatorStuck):
                if ch == 4:
                    thr[2] = self._engine_cmd if f.at is None else f.at
                else:
                    lo, hi = self.limits[ch]
                    at = self.x[SERVO0 + 3 * ch + 1] if f.at is None else lo + 0.5 * (f.at + 1) * (hi - lo)
                    acts[ch] = replace(acts[ch], stuck_rad=at)
            elif isinstance(f, ActuatorRateLimit) and ch != 4:
                acts[ch] = replace(acts[ch], rate_limit_rad_s=f.rate_rad_s)
            elif isinstance(f, EnginePowerLoss):
                power *= f.factor
            elif isinstance(f, TailRotorLoss):
                tail *= f.factor
            elif isinstance(f, PayloadChange):
                payload_kg += f.mass_kg
                payload_pos = f.position_body_m
            elif isinstance(f, CgShift):
                cg = [a + b for a, b in zip(cg, f.offset_body_m)]
            elif isinstance(f, GpsLoss):
                gps_ok = False
            elif isinstance(f, GyroBiasJump):
                gyro_bias = [a + b for a, b in zip(gyro_bias, f.bias_rad_s)]
            elif isinstance(f, FuelLeak):
                leak_ml_s += f.rate_ml_s
        self._thr_fault = tuple(thr)
        self.fuel.leak_ml_s = leak_ml_s
        power *= self._fuel_power_factor  # 0 once the tank is dry
        self._use_faults(PhysicsFaults(tuple(acts), power, tail, payload_kg, payload_pos, tuple(cg)))
        self.sensors.set_gps_available(gps_ok)
        self.sensors.imu.set_gyro_fault_bias(*gyro_bias)

    # --- fuel ---------------------------------------------------------------------------------
    def _fuel_ran_dry(self) -> None:
        """The tank is empty: the engine delivers no power from now on (like an engine_power
        fault with factor 0, on top of any active faults; rebuilt once)."""
        self.fuel_exhausted_t_s = self.time_s
        self._fuel_power_factor = 0.0
        self._use_faults(replace(self.model.faults, engine_power_factor=0.0))

    def _use_faults(self, pf: PhysicsFaults) -> None:
        """Fly the model with physical faults ``pf`` (rebuilt only when they changed)."""
        if pf != self.model.faults:
            self.model = self._base.rebuilt(faults=pf)
            self.stepper = Stepper(self.model)
            self._acts_clean = pf.actuators == _CLEAN_ACTUATORS
