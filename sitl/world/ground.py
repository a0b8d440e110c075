"""Ground contact of the X-Cell's skids: spring-damper feet with stick-slip friction.

Four contact points (front and rear of each skid, body axes from the c.g.) meet a flat ground
plane at NED down = ``ground_d_m``. Each foot in contact carries a normal force
k*depth + c*depth_rate (never pulling) and a tangential "bristle" force: a spring-damper to
an anchor point on the ground, limited to mu * normal force. While the limit holds the foot
sticks (a parked helicopter does not creep); when it is exceeded the anchor is dragged along
(sliding friction). Anchors are updated once per physics step by :meth:`GroundContact.update`,
so the force is a smooth function of the state inside an RK4 step.

Defaults give ~1 cm static deflection, a vertical mode of ~31 rad/s with damping ratio ~0.7
(no bounce) and mu = 0.6. ``events`` reports touchdowns (vertical speed), hard landings and
rollovers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SkidGeometry:
    """Contact points and ground properties. Positions in m, body axes from the c.g."""

    points_body_m: tuple[tuple[float, float, float], ...] = (
        (0.25, -0.20, 0.33), (-0.25, -0.20, 0.33), (0.25, 0.20, 0.33), (-0.25, 0.20, 0.33),
    )
    k_n_per_point: float = 2000.0  # N/m
    c_n_per_point: float = 90.0  # N s/m
    k_t_per_point: float = 2000.0  # N/m
    c_t_per_point: float = 90.0  # N s/m
    mu: float = 0.6
    hard_landing_m_s: float = 2.0  # touchdown vertical speed counted as a hard landing
    rollover_rad: float = math.radians(60.0)  # tilt on the ground counted as a rollover


@dataclass(frozen=True)
class ContactEvent:
    """Something the ground saw: kind is 'touchdown', 'liftoff', 'hard_landing' or 'rollover'."""

    kind: str
    t_s: float
    vertical_speed_m_s: float = 0.0


class GroundContact:
    """The contact model; ``force`` is the callable the model's right-hand side takes."""

    def __init__(self, geometry: SkidGeometry = SkidGeometry(), ground_d_m: float = 0.0,
                 parked: bool = True) -> None:
        """``parked``: the vehicle starts resting on the ground (no touchdown event for it)."""
        self.geometry = geometry
        self.ground_d_m = ground_d_m
        n = len(geometry.points_body_m)
        self._anchors: list[tuple[float, float] | None] = [None] * n
        self.reach_m = max(math.sqrt(x * x + y * y + z * z) for x, y, z in geometry.points_body_m)
        self.on_ground = parked
        self.events: list[ContactEvent] = []
        self.crashed = False
        self.force = self._make_force()

    def static_deflection_m(self, mass_kg: float, g: float = 9.81) -> float:
        n = len(self.geometry.points_body_m)
        return mass_kg * g / (n * self.geometry.k_n_per_point)

    def resting_z_d(self, mass_kg: float, g: float = 9.81) -> float:
        """NED down of the c.g. when parked level on the ground."""
        zb = max(p[2] for p in self.geometry.points_body_m)
        return self.ground_d_m - zb + self.static_deflection_m(mass_kg, g)

    def _make_force(self):
        geo = self.geometry
        pts = geo.points_body_m
        kn, cn, kt, ct_, mu = geo.k_n_per_point, geo.c_n_per_point, geo.k_t_per_point, \
            geo.c_t_per_point, geo.mu
        anchors = self._anchors
        ground = self.ground_d_m
        reach = self.reach_m

        def force(x, sf, cf, st, ct, sp, cp):
            zd = x[11]
            if zd + reach < ground:
                return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            u, v, w, pr, qr, rr, xn, ye = x[0], x[1], x[2], x[6], x[7], x[8], x[9], x[10]
            # columns of L_BI^T: body axes expressed in NED
            l11, l12, l13 = ct * cp, ct * sp, -st
            l21, l22, l23 = sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct
            l31, l32, l33 = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
            fx = fy = fz = mx = my = mz = 0.0
            for i, (rx, ry, rz) in enumerate(pts):
                pd = zd + l13 * rx + l23 * ry + l33 * rz
                depth = pd - ground
                if depth <= 0.0:
                    continue
                # foot velocity, body then NED
                vbx = u + qr * rz - rr * ry
                vby = v + rr * rx - pr * rz
                vbz = w + pr * ry - qr * rx
                vn = l11 * vbx + l21 * vby + l31 * vbz
                ve = l12 * vbx + l22 * vby + l32 * vbz
                vd = l13 * vbx + l23 * vby + l33 * vbz
                fn = kn * depth + cn * vd
                if fn <= 0.0:
                    continue
                pn = xn + l11 * rx + l21 * ry + l31 * rz
                pe = ye + l12 * rx + l22 * ry + l32 * rz
                a = anchors[i]
                if a is None:
                    a = (pn, pe)
                ftn = -kt * (pn - a[0]) - ct_ * vn
                fte = -kt * (pe - a[1]) - ct_ * ve
                mag = math.sqrt(ftn * ftn + fte * fte)
                lim = mu * fn
                if mag > lim:
                    s = lim / mag
                    ftn *= s
                    fte *= s
                fdn = -fn
                # NED -> body
                bx = l11 * ftn + l12 * fte + l13 * fdn
                by = l21 * ftn + l22 * fte + l23 * fdn
                bz = l31 * ftn + l32 * fte + l33 * fdn
                fx += bx
                fy += by
                fz += bz
                mx += ry * bz - rz * by
                my += rz * bx - rx * bz
                mz += rx * by - ry * bx
            return fx, fy, fz, mx, my, mz

        # what sitl.model.fast needs to build this force in C: the constants it was built with
        # and the live anchors list (a plain closure: no reference cycle through self)
        spec = self.contact_spec()
        force.contact_spec = lambda: dict(spec)
        return force

    def contact_spec(self) -> dict:
        """What a compiled copy of :attr:`force` needs: the foot points (m, body axes from the
        c.g.), the per-foot constants (N/m, N s/m, -), the ground plane ``ground_d_m`` (m, NED
        down), ``reach_m`` (m) and the live ``anchors`` list itself (each None or (north_m,
        east_m)) -- :meth:`update` mutates that list in place, so a holder of it reads the
        anchors current at every call."""
        geo = self.geometry
        return {
            "points_body_m": geo.points_body_m,
            "k_n_per_point": geo.k_n_per_point,
            "c_n_per_point": geo.c_n_per_point,
            "k_t_per_point": geo.k_t_per_point,
            "c_t_per_point": geo.c_t_per_point,
            "mu": geo.mu,
            "ground_d_m": self.ground_d_m,
            "reach_m": self.reach_m,
            "anchors": self._anchors,
        }

    def update(self, x, t_s: float) -> None:
        """After a physics step at state ``x``: move sliding anchors, note events."""
        geo = self.geometry
        zd = x[11]
        if zd + self.reach_m < self.ground_d_m:
            if self.on_ground:
                self.events.append(ContactEvent("liftoff", t_s))
            self.on_ground = False
            for i in range(len(self._anchors)):
                self._anchors[i] = None
            return
        phi, theta, psi = x[3], x[4], x[5]
        sf, cf, st, ct, sp, cp = (math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta),
                                  math.sin(psi), math.cos(psi))
        l11, l12, l13 = ct * cp, ct * sp, -st
        l21, l22, l23 = sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct
        l31, l32, l33 = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
        any_contact = False
        for i, (rx, ry, rz) in enumerate(geo.points_body_m):
            pd = zd + l13 * rx + l23 * ry + l33 * rz
            if pd <= self.ground_d_m:
                self._anchors[i] = None
                continue
            any_contact = True
            pn = x[9] + l11 * rx + l21 * ry + l31 * rz
            pe = x[10] + l12 * rx + l22 * ry + l32 * rz
            a = self._anchors[i]
            if a is None:
                self._anchors[i] = (pn, pe)
                continue
            fn = geo.k_n_per_point * (pd - self.ground_d_m)
            lim = geo.mu * fn
            dn, de = pn - a[0], pe - a[1]
            stretch = math.hypot(dn, de)
            if geo.k_t_per_point * stretch > lim and stretch > 0.0:
                keep = lim / (geo.k_t_per_point * stretch)
                self._anchors[i] = (pn - dn * keep, pe - de * keep)
        if self.on_ground and not any_contact:
            self.events.append(ContactEvent("liftoff", t_s))
        if any_contact and not self.on_ground:
            vd = -x[0] * st + x[1] * sf * ct + x[2] * cf * ct
            self.events.append(ContactEvent("touchdown", t_s, vd))
            if vd > geo.hard_landing_m_s:
                self.events.append(ContactEvent("hard_landing", t_s, vd))
                self.crashed = True
        self.on_ground = any_contact
        if any_contact and (abs(phi) > geo.rollover_rad or abs(theta) > geo.rollover_rad) \
                and not self.crashed:
            self.events.append(ContactEvent("rollover", t_s))
            self.crashed = True

    def reset(self) -> None:
        self._anchors[:] = [None] * len(self._anchors)
        self.on_ground = False
        self.events.clear()
        self.crashed = False
