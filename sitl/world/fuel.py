"""The glow-engine fuel tank (truth): consumption from the engine's shaft power, and leaks.

Model
-----
The engine burns fuel at a constant brake-specific fuel consumption (BSFC) on its shaft power
P = Q_e * Omega (engine torque times rotor speed, W)::

    mass flow   [kg/s] = BSFC [kg/kWh] * P [W] / 3.6e6 [J/kWh]
    volume flow [ml/s] = mass flow [kg/s] / density [kg/L] * 1000 [ml/L]

so ``ml_per_joule = BSFC / 3.6e6 / density * 1e3``. The defaults are a typical X-Cell 60 tank
(500 ml) and typical values for a methanol glow engine (BSFC 1.8 kg/kWh, fuel density
0.80 kg/L; typical glow engine, assumption -- glow engines are thirsty, 1.5-2.5 kg/kWh, and
methanol/nitromethane/oil blends weigh 0.79-0.85 kg/L). With them 1 kJ of shaft work burns
0.625 ml.

Hover endurance of this model (physical profile, hover trim ``sitl.model.trim.trim(PHYSICAL,
0.0)``): throttle 0.596 of P_max 2000 W, i.e. P = Q_e * Omega = 7.13 N m * 167 rad/s =
1191 W, a flow of 0.745 ml/s (2.68 L/h), so a full 500 ml tank lasts 672 s = 11.2 min of
hover (``tests/test_fuel_model.py`` recomputes these figures from the model).

Simplifications (documented choices): the fuel's mass (0.4 kg full) is NOT subtracted from the
vehicle's mass (the airframe keeps its 8.2 kg); BSFC does not vary with throttle or rotor speed;
an idling engine (P_idle = 0 in the model's parameters) burns nothing; the last drops burn
like the first (no unusable fuel, no lean run before the stop).

A leak (the ``fuel_leak`` fault) drains the tank at a fixed rate downstream of nothing: the
fuel-flow sensor between tank and carburettor does not see it, so a gauge that integrates the
flow sensor over-estimates what is left.

Hot path: :meth:`FuelTank.step` runs once per 400 Hz physics step and costs a few float
operations (no allocation).
"""

from __future__ import annotations

#: J per kWh
J_PER_KWH = 3.6e6

DEFAULT_CAPACITY_ML = 500.0
DEFAULT_BSFC_KG_PER_KWH = 1.8
DEFAULT_DENSITY_KG_PER_L = 0.80


def fuel_ml_per_joule(bsfc_kg_per_kwh: float, density_kg_per_l: float) -> float:
    """Fuel volume burnt per joule of shaft work (ml/J) at a BSFC (kg/kWh) and density (kg/L)."""
    return bsfc_kg_per_kwh / J_PER_KWH / density_kg_per_l * 1e3


class FuelTank:
    """One fuel tank and the engine's consumption from it (see the module docstring).

    ``capacity_ml``: tank volume; ``initial_ml``: fuel at the start (None: full).
    State (ml unless named): ``remaining_ml``; ``consumed_ml`` burnt by the engine (what a
    fuel-flow sensor in the feed line counts); ``leaked_ml`` lost through a leak;
    ``flow_ml_s`` the engine's flow over the last step; ``leak_ml_s`` the leak rate (set by
    the fault); ``exhausted`` True once the tank has run dry.
    """

    __slots__ = ("capacity_ml", "initial_ml", "bsfc_kg_per_kwh", "density_kg_per_l",
                 "ml_per_joule", "remaining_ml", "consumed_ml", "leaked_ml", "flow_ml_s",
                 "leak_ml_s", "exhausted")

    def __init__(self, capacity_ml: float = DEFAULT_CAPACITY_ML, initial_ml: float | None = None,
                 bsfc_kg_per_kwh: float = DEFAULT_BSFC_KG_PER_KWH,
                 density_kg_per_l: float = DEFAULT_DENSITY_KG_PER_L) -> None:
        if not capacity_ml > 0.0:
            raise ValueError(f"capacity_ml must be > 0, got {capacity_ml}")
        initial = capacity_ml if initial_ml is None else initial_ml
        if not 0.0 <= initial <= capacity_ml:
            raise ValueError(f"initial_ml must be in 0..{capacity_ml:g}, got {initial}")
        if not bsfc_kg_per_kwh > 0.0 or not density_kg_per_l > 0.0:
            raise ValueError("bsfc_kg_per_kwh and density_kg_per_l must be > 0")
        self.capacity_ml = float(capacity_ml)
        self.initial_ml = float(initial)
        self.bsfc_kg_per_kwh = float(bsfc_kg_per_kwh)
        self.density_kg_per_l = float(density_kg_per_l)
        self.ml_per_joule = fuel_ml_per_joule(bsfc_kg_per_kwh, density_kg_per_l)
        self.remaining_ml = float(initial)
        self.consumed_ml = 0.0
        self.leaked_ml = 0.0
        self.flow_ml_s = 0.0
        self.leak_ml_s = 0.0
        self.exhausted = initial <= 0.0

    def flow_ml_s_at(self, engine_power_w: float) -> float:
        """Engine fuel flow (ml/s) at a shaft power (W)."""
        return engine_power_w * self.ml_per_joule if engine_power_w > 0.0 else 0.0

    def endurance_s(self, engine_power_w: float) -> float:
        """How long the remaining fuel lasts at a constant shaft power (s; inf at 0 W)."""
        flow = self.flow_ml_s_at(engine_power_w) + self.leak_ml_s
        return self.remaining_ml / flow if flow > 0.0 else float("inf")

    def step(self, engine_power_w: float, dt_s: float) -> bool:
        """Burn fuel for ``dt_s`` at shaft power ``engine_power_w`` (W; <= 0 burns nothing) and
        drain the leak. Returns True on the one step the tank runs dry (then stays empty)."""
        rem = self.remaining_ml
        if rem <= 0.0:
            self.flow_ml_s = 0.0
            return False
        flow = engine_power_w * self.ml_per_joule if engine_power_w > 0.0 else 0.0
        self.flow_ml_s = flow
        burn = flow * dt_s
        leak = self.leak_ml_s * dt_s
        if burn + leak < rem:
            self.remaining_ml = rem - burn - leak
            self.consumed_ml += burn
            self.leaked_ml += leak
            return False
        # the last drop: share it between the engine and the leak in proportion
        k = rem / (burn + leak)
        self.consumed_ml += burn * k
        self.leaked_ml += leak * k
        self.remaining_ml = 0.0
        self.exhausted = True
        return True

    def summary(self) -> dict[str, float]:
        """Plain numbers for the SITL's status and summary (ml)."""
        return {"capacity_ml": self.capacity_ml, "initial_ml": self.initial_ml,
                "remaining_ml": self.remaining_ml, "consumed_ml": self.consumed_ml,
                "leaked_ml": self.leaked_ml, "exhausted": self.exhausted}


__all__ = ["DEFAULT_BSFC_KG_PER_KWH", "DEFAULT_CAPACITY_ML", "DEFAULT_DENSITY_KG_PER_L",
           "FuelTank", "J_PER_KWH", "fuel_ml_per_joule"]
