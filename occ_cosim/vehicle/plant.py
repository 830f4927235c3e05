"""The ego plant: a nonlinear single-track model with Fiala brush tyres (docs/model.md).

State ``VehicleState`` (uy_mps, yaw_rate_radps, ux_mps, psi_rad, north_m, east_m, s_m, lat_m): body-frame lateral
velocity, yaw rate, longitudinal velocity; Gerdes heading from North, North, East; distance along the path and
lateral deviation from it (the study's [Uy, r, Ux, Psi, N, E, s, e]). Inputs: steer angle delta
and longitudinal acceleration command a_x, limited in value and rate before they reach the car.

Forces: the sum of longitudinal forces is m a_x; drive goes to the front axle only (front-wheel drive), braking is
split 70 % front / 30 % rear (the rear force is never positive). Normal loads include quasi-static longitudinal
transfer. Each axle's lateral force follows the Fiala brush model with its maximum derated by the friction circle,
Fy_max = sqrt((mu Fz)^2 - Fx^2).

Low speed: the slip angles are computed with Ux clamped at ``slip_ux_min_mps`` and, after each step, Uy and r are
blended towards the kinematic single-track values, fully kinematic below 1.5 m/s and fully dynamic above 3.5 m/s
(AMZ fssim's ``f_kin_correction``). Ux is clamped at 0 with the brakes holding, so the car starts from rest, stops
without a singularity and never reverses.

The state is Python floats (an 8-element state is faster in scalar ``math`` than in numpy calls); the RK4 step is
compiled (``occ_cosim.core.compiled.vehicle_rk4``) and tested against its plain-Python reference, ``rk4_reference``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from occ_cosim.core import compiled
from occ_cosim.core.geometry import PathFrame
from occ_cosim.core.params import check_ranges

G_MPS2 = 9.81


class VehicleState(NamedTuple):
    """The plant's state, named: body-frame velocities, Gerdes heading, world position and path-frame position."""

    uy_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    ux_mps: float = 0.0
    psi_rad: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    s_m: float = 0.0
    lat_m: float = 0.0


class VehicleError(ValueError):
    """Non-finite state or inputs, or parameters out of physical range."""


@dataclass(frozen=True)
class VehicleParams:
    """Default: the Dynamic Design Lab's front-wheel-drive VW GTI "Niki", from
    ``dynamicdesignlab/ros2-mpc/rooster/config/vehicles/niki_parameters.yaml`` (mass, yaw inertia, axle distances,
    per-axle cornering stiffness, friction, CG height, drive and brake fractions). Actuator limits: the X1
    controller's |delta| <= 18 deg and 0.344 rad/s slew (StanfordASL/Pigeon.jl); acceleration limits and rate are
    ours (a comfortable drive, a firm emergency brake)."""

    mass_kg: float = 1868.0
    iz_kgm2: float = 3049.0
    a_m: float = 1.19              # centre of gravity to front axle
    b_m: float = 1.44              # centre of gravity to rear axle
    h_cg_m: float = 0.55
    c_alpha_front_npr: float = 120_000.0
    c_alpha_rear_npr: float = 200_000.0
    mu_front: float = 0.85
    mu_rear: float = 0.90
    drive_front_frac: float = 1.0   # front-wheel drive
    brake_front_frac: float = 0.70  # the study's 70/30 split
    delta_max_rad: float = math.radians(18.0)
    delta_rate_max_radps: float = 0.344
    ax_max_mps2: float = 3.0
    ax_min_mps2: float = -7.0
    ax_rate_max_mps3: float = 20.0        # how fast a_x may rise (drive torque builds up)
    ax_brake_rate_max_mps3: float = 50.0  # how fast it may fall (brake pressure builds up: full braking in 0.14 s)
    kin_blend_low_mps: float = 1.5   # fully kinematic below
    kin_blend_high_mps: float = 3.5  # fully dynamic above
    slip_ux_min_mps: float = 1.0

    _RANGES = {
        "mass_kg": (300.0, 10000.0), "iz_kgm2": (100.0, 50000.0), "a_m": (0.3, 4.0), "b_m": (0.3, 4.0),
        "h_cg_m": (0.0, 2.0), "c_alpha_front_npr": (1e3, 1e6), "c_alpha_rear_npr": (1e3, 1e6),
        "mu_front": (0.05, 2.0), "mu_rear": (0.05, 2.0), "drive_front_frac": (0.0, 1.0),
        "brake_front_frac": (0.0, 1.0), "delta_max_rad": (0.01, 1.0), "delta_rate_max_radps": (0.01, 10.0),
        "ax_max_mps2": (0.1, 15.0), "ax_min_mps2": (-15.0, -0.1), "ax_rate_max_mps3": (0.1, 1000.0),
        "ax_brake_rate_max_mps3": (0.1, 1000.0),
        "kin_blend_low_mps": (0.0, 10.0), "kin_blend_high_mps": (0.1, 20.0), "slip_ux_min_mps": (0.1, 5.0),
    }

    def __post_init__(self) -> None:
        check_ranges(self, ((f.name, *self._RANGES[f.name]) for f in fields(self)), error=VehicleError)
        if self.kin_blend_high_mps <= self.kin_blend_low_mps:
            raise VehicleError("VehicleParams.kin_blend_high_mps must be greater than kin_blend_low_mps")

    @property
    def wheelbase_m(self) -> float:
        return self.a_m + self.b_m

    @property
    def understeer_gradient_radpmps2(self) -> float:
        """K in delta = L / R + K a_y: m (b / (L C_f) - a / (L C_r))."""
        L = self.wheelbase_m
        return self.mass_kg * (self.b_m / (L * self.c_alpha_front_npr) - self.a_m / (L * self.c_alpha_rear_npr))


# -- tyres -----------------------------------------------------------------------------------------------------------
def derated_max(mu: float, fz_n: float, fx_n: float) -> float:
    """Friction circle: the lateral force left once the axle carries Fx."""
    cap = mu * fz_n
    return math.sqrt(cap * cap - fx_n * fx_n) if abs(fx_n) < cap else 0.0


def _fiala_slip(alpha_rad: float, c_alpha_npr: float, fy_max_n: float) -> tuple[float, float]:
    """(tan a, x = |tan a| / tan(a_sl)) with tan(a_sl) = 3 Fy_max / C: x >= 1 is sliding."""
    t = math.tan(alpha_rad)
    return t, abs(t) * c_alpha_npr / (3.0 * fy_max_n)


def fiala_lateral(alpha_rad: float, c_alpha_npr: float, fy_max_n: float) -> float:
    """Fiala brush model: Fy = -C tan(a) (1 - x + x^2/3), x = |tan a| / tan(a_sl), tan(a_sl) = 3 Fy_max / C;
    -Fy_max sgn(a) beyond the sliding slip."""
    if fy_max_n <= 0.0:
        return 0.0
    t, x = _fiala_slip(alpha_rad, c_alpha_npr, fy_max_n)
    if x >= 1.0:
        return -math.copysign(fy_max_n, alpha_rad)
    return -c_alpha_npr * t * (1.0 - x + x * x / 3.0)


def fiala_inverse(fy_n: float, c_alpha_npr: float, fy_max_n: float) -> float:
    """The slip angle giving Fy (|Fy| < Fy_max): tan a = -sgn(Fy) tan(a_sl) (1 - (1 - |Fy| / Fy_max)^(1/3))."""
    if not abs(fy_n) < fy_max_n:
        raise VehicleError(f"fiala_inverse: |fy_n| must be below fy_max_n = {fy_max_n:g} (got {fy_n!r})")
    tan_sl = 3.0 * fy_max_n / c_alpha_npr
    return math.atan(-math.copysign(tan_sl * (1.0 - (1.0 - abs(fy_n) / fy_max_n) ** (1.0 / 3.0)), fy_n))


def fiala_stiffness(alpha_rad: float, c_alpha_npr: float, fy_max_n: float) -> float:
    """-dFy/dalpha, the local cornering stiffness (0 when saturated): the MPC linearises the tyres with it."""
    if fy_max_n <= 0.0:
        return 0.0
    t, x = _fiala_slip(alpha_rad, c_alpha_npr, fy_max_n)
    if x >= 1.0:
        return 0.0
    return c_alpha_npr * (1.0 - x) ** 2 * (1.0 + t * t)


class AxleForces(NamedTuple):
    fxf_n: float
    fxr_n: float
    fyf_n: float
    fyr_n: float
    fzf_n: float
    fzr_n: float
    alpha_f_rad: float
    alpha_r_rad: float


# -- the model -------------------------------------------------------------------------------------------------------
class Vehicle:
    """Integrates the single-track model; ``step(delta_cmd, ax_cmd, dt)`` applies actuator limits and rates."""

    def __init__(self, params: VehicleParams | None = None, frame: PathFrame | None = None) -> None:
        self.p = params or VehicleParams()
        if frame is None:
            from occ_cosim.world.site import default_map

            frame = default_map().frame
        self.frame = frame
        self.state = VehicleState()
        self.delta_rad = 0.0   # applied (after limits and slew)
        self.ax_mps2 = 0.0

    def reset(self, s_m: float = 0.0, e_m: float = 0.0, ux_mps: float = 0.0, dpsi_rad: float = 0.0) -> None:
        """Place the car on the path at (s, e) with heading error dpsi, moving straight at Ux."""
        e_w, n_w = self.frame.to_world(s_m, e_m)
        self.state = VehicleState(0.0, 0.0, float(ux_mps), self.frame.heading_rad + dpsi_rad, float(n_w),
                                  float(e_w), float(s_m), float(e_m))
        self.delta_rad = 0.0
        self.ax_mps2 = 0.0
        self._check(self.state, "state")

    def forces(self, x, delta_rad: float, ax_mps2: float) -> AxleForces:
        """Axle forces for a state laid out as ``VehicleState`` (a VehicleState or a sequence in its order)."""
        p = self.p
        uy, r, ux = x[:3]
        fx = p.mass_kg * ax_mps2
        if ux <= 0.0 and fx < 0.0:
            fx = 0.0  # at rest the brakes hold; they do not push the car backwards
        if fx >= 0.0:
            fxf, fxr = p.drive_front_frac * fx, (1.0 - p.drive_front_frac) * fx
        else:
            fxf, fxr = p.brake_front_frac * fx, (1.0 - p.brake_front_frac) * fx
        L = p.wheelbase_m
        fzf = (p.mass_kg * G_MPS2 * p.b_m - p.h_cg_m * fx) / L
        fzr = (p.mass_kg * G_MPS2 * p.a_m + p.h_cg_m * fx) / L
        ux_slip = max(ux, p.slip_ux_min_mps)
        alpha_f = math.atan2(uy + p.a_m * r, ux_slip) - delta_rad
        alpha_r = math.atan2(uy - p.b_m * r, ux_slip)
        fyf = fiala_lateral(alpha_f, p.c_alpha_front_npr, derated_max(p.mu_front, fzf, fxf))
        fyr = fiala_lateral(alpha_r, p.c_alpha_rear_npr, derated_max(p.mu_rear, fzr, fxr))
        return AxleForces(fxf, fxr, fyf, fyr, fzf, fzr, alpha_f, alpha_r)

    def derivatives(self, x, delta_rad: float, ax_mps2: float) -> list:
        p = self.p
        uy, r, ux, psi = x[:4]
        f = self.forces(x, delta_rad, ax_mps2)
        cd, sd = math.cos(delta_rad), math.sin(delta_rad)
        fy_front = f.fyf_n * cd + f.fxf_n * sd
        duy = (fy_front + f.fyr_n) / p.mass_kg - r * ux
        dr = (p.a_m * fy_front - p.b_m * f.fyr_n) / p.iz_kgm2
        dux = (f.fxf_n * cd - f.fyf_n * sd + f.fxr_n) / p.mass_kg + r * uy
        sp, cp = math.sin(psi), math.cos(psi)
        de_w = -ux * sp - uy * cp
        dn_w = ux * cp - uy * sp
        dpsi = psi - self.frame.heading_rad  # straight path: curvature 0
        ds = ux * math.cos(dpsi) - uy * math.sin(dpsi)
        de = ux * math.sin(dpsi) + uy * math.cos(dpsi)
        return [duy, dr, dux, r, dn_w, de_w, ds, de]

    def step(self, delta_cmd_rad: float, ax_cmd_mps2: float, dt_s: float) -> None:
        """Advance by dt with the commands held (RK4), after actuator limits and rates."""
        isfinite = math.isfinite  # (called 100 times a simulated second)
        if not (isfinite(delta_cmd_rad) and isfinite(ax_cmd_mps2) and isfinite(dt_s)):
            self._check([delta_cmd_rad, ax_cmd_mps2, dt_s], "inputs (delta_cmd_rad, ax_cmd_mps2, dt_s)")
        if not 0.0 < dt_s <= 0.1:
            raise VehicleError(f"Vehicle.step dt_s must be in (0, 0.1] (got {dt_s!r})")
        p = self.p
        d_lim = p.delta_rate_max_radps * dt_s
        delta = min(max(delta_cmd_rad, self.delta_rad - d_lim, -p.delta_max_rad), self.delta_rad + d_lim,
                    p.delta_max_rad)
        ax = min(max(ax_cmd_mps2, self.ax_mps2 - p.ax_brake_rate_max_mps3 * dt_s, p.ax_min_mps2),
                 self.ax_mps2 + p.ax_rate_max_mps3 * dt_s, p.ax_max_mps2)
        self.delta_rad, self.ax_mps2 = delta, ax
        x = self.state
        if x.ux_mps <= 0.0 and ax <= 0.0:
            return  # at rest with the brakes on: nothing moves (steering at standstill turns the wheels only)
        # The RK4 step, coming to rest inside it, and the low-speed blend: compiled.vehicle_advance (``_advance``
        # is the same in Python over ``rk4_reference``, what it is tested against).
        xn, finite = compiled.vehicle_advance(x, delta, ax, dt_s, self._packed, *self._blend)
        if not finite:
            self._check(xn, "state")
        self.state = VehicleState._make(xn)

    def _advance(self, x: VehicleState, delta: float, ax: float, dt_s: float) -> VehicleState:
        """The step's motion in plain Python (the reference of ``compiled.vehicle_advance``)."""
        p = self.p
        xn = self.rk4_reference(x, delta, ax, dt_s)
        if xn.ux_mps <= 0.0:
            # It comes to rest inside the step: integrate only up to that instant (Ux linear in between), so the
            # car never rolls back, then no reverse and no residual lateral motion.
            if x.ux_mps > 0.0:
                xn = self.rk4_reference(x, delta, ax, dt_s * x.ux_mps / (x.ux_mps - xn.ux_mps))
            xn = xn._replace(ux_mps=0.0, uy_mps=0.0, yaw_rate_radps=0.0)
        # Low-speed blend towards the kinematic single-track model (well defined down to rest).
        w = (xn.ux_mps - p.kin_blend_low_mps) / (p.kin_blend_high_mps - p.kin_blend_low_mps)
        if w < 1.0:
            w = max(w, 0.0)
            r_kin = math.tan(delta) * xn.ux_mps / p.wheelbase_m
            xn = xn._replace(yaw_rate_radps=w * xn.yaw_rate_radps + (1.0 - w) * r_kin,
                             uy_mps=w * xn.uy_mps + (1.0 - w) * r_kin * p.b_m)
        return xn

    @functools.cached_property
    def _blend(self) -> tuple[float, float, float, float]:
        """The low-speed blend's constants, as ``compiled.vehicle_advance`` takes them."""
        p = self.p
        return p.kin_blend_low_mps, p.kin_blend_high_mps, p.wheelbase_m, p.b_m

    @functools.cached_property
    def _packed(self) -> np.ndarray:
        return np.array([getattr(self.p, name) for name in compiled.VEHICLE_FIELDS]
                        + [G_MPS2, self.frame.heading_rad])

    def rk4_reference(self, x: VehicleState, delta: float, ax: float, dt_s: float) -> VehicleState:
        """The RK4 step in plain Python over ``derivatives`` (what the compiled step is tested against)."""
        k1 = self.derivatives(x, delta, ax)
        k2 = self.derivatives([xi + 0.5 * dt_s * ki for xi, ki in zip(x, k1)], delta, ax)
        k3 = self.derivatives([xi + 0.5 * dt_s * ki for xi, ki in zip(x, k2)], delta, ax)
        k4 = self.derivatives([xi + dt_s * ki for xi, ki in zip(x, k3)], delta, ax)
        h6 = dt_s / 6.0
        return VehicleState._make(xi + h6 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))

    @staticmethod
    def _check(values, what: str) -> None:
        if not all(map(math.isfinite, values)):
            raise VehicleError(f"Vehicle: non-finite {what}: {list(values)!r}")
