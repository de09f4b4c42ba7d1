"""Longitudinal dynamics of an inland vessel in a river: pure array functions, batched.

The study's momentum balance (after Linke 2015)::

    m_eff dv/dt = T_eff(P, v_r) - W_hull(v_r) - W_hyd(v_r) - W_g(v_str)

filled with public, standard inland-ship relations (see
``../shared/reference/vessel_dynamics.md``, mirrored in ``docs/dynamics.md``):

============================  ===========================================================
term                          relation (source)
============================  ===========================================================
effective mass                ``m_eff = (1 + k_added) m``, 5 % surge added mass (Clarke 1983)
thrust                        actuator disk from delivered power, wake and thrust deduction
return current, limit speed   Schijf (1949): continuity and Bernoulli in a rectangular profile
viscous resistance            ITTC-1957 friction with the shallow-water correction of Zeng et
                              al. (2019), form factor, appendages, correlation allowance
wave resistance               Holtrop and Mennen (1982) at the Karpov-corrected speed
surface slope                 Manning-Strickler slope pulling along the stream
squat                         Barrass, for grounding detection
squat speed                   its inverse: the speed through the water of a given squat
============================  ===========================================================

All functions take arrays (a batch of vessels, or a batch of river states) and never return
NaN or inf for inputs in their documented ranges. They compute in the namespace of their
inputs (:func:`ais_follow.arrays.namespace`): numpy arrays give numpy, JAX arrays give
``jax.numpy``, so the same functions run jitted (:mod:`ais_follow.sim.jax_backend`); there are
no in-place updates and the solvers run a fixed number of iterations.

Speeds: ``v`` over ground, ``v_str`` the
stream along the direction of travel (negative when going upstream), ``v_r = v - v_str`` the
speed through the water. SI units throughout (m, s, kg, N, W).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from ais_follow.arrays import namespace, where_computed
from ais_follow.errors import ConfigError

G = 9.81
"""Gravitational acceleration, m/s^2."""


@dataclass(frozen=True)
class VesselParams:
    """A vessel and its propulsion, with every coefficient's source.

    Parameters
    ----------
    mass_kg
        Displacement mass, kg (study: 3174 t).
    length_m, beam_m, draught_m
        Hull length, beam and draught, m (study: 110, 11.4, 2.8).
    p_max_w
        Maximum engine power, W (study: 1 MW); no negative power.
    rho_kg_m3
        Water density, kg/m^3.
    nu_m2_s
        Kinematic viscosity of water, m^2/s.
    added_mass
        Surge added mass as a share of the mass (about 5 %, Clarke 1983; a calibrated 110 m
        inland ship in nikpau/mmgdynamics has 4.8 %).
    eta_transmission
        Shaft and gearbox efficiency, delivered over brake power (0.98 x 0.96).
    wake
        Wake fraction (calibrated 110 m inland ship, mmgdynamics).
    thrust_deduction
        Thrust deduction fraction (same source).
    propeller_diameter_m
        Propeller diameter, m (same source).
    eta_q
        Non-ideal factor of the actuator disk: the calibration knob. 0.6 gives about 5.1 m/s
        through deep wide water at 1 MW (the reference's sanity range).
    midship_coefficient
        Mid-ship section coefficient ``C_M`` (about 0.998 for inland ships).
    hull_block_coefficient
        Block coefficient at which the Holtrop-Mennen shape relations are evaluated; they
        are valid only to a prismatic coefficient of about 0.85, so 0.85 is used while the
        true mass is kept.
    wetted_surface_m2
        Wetted surface ``S``, m^2 (Holtrop-Mennen at ``C_B = 0.85``: about 1610 m^2).
    form_factor
        ``1 + k1`` (Holtrop-Mennen at ``C_B = 0.85``: about 1.20).
    appendage_share, appendage_form_factor
        Appendage wetted surface as a share of ``S`` (0.05) and its ``1 + k2`` (2.5).
    correlation_allowance
        ``C_A`` (Holtrop-Mennen: 5.9e-4 for this length).
    waterplane_coefficient
        ``C_WP`` of the hull for the entrance angle (0.90, a full inland hull).
    lcb_percent
        Longitudinal centre of buoyancy, % of length forward of midship (0).
    strickler_m13_s
        Manning-Strickler coefficient ``k_St`` of the river bed, m^(1/3)/s (35).
    """

    mass_kg: float = 3_174_000.0
    length_m: float = 110.0
    beam_m: float = 11.4
    draught_m: float = 2.8
    p_max_w: float = 1_000_000.0
    rho_kg_m3: float = 1000.0
    nu_m2_s: float = 1.0e-6
    added_mass: float = 0.05
    eta_transmission: float = 0.94
    wake: float = 0.40
    thrust_deduction: float = 0.20
    propeller_diameter_m: float = 1.7
    eta_q: float = 0.60
    midship_coefficient: float = 0.998
    hull_block_coefficient: float = 0.85
    wetted_surface_m2: float = 1610.0
    form_factor: float = 1.20
    appendage_share: float = 0.05
    appendage_form_factor: float = 2.5
    correlation_allowance: float = 5.9e-4
    waterplane_coefficient: float = 0.90
    lcb_percent: float = 0.0
    strickler_m13_s: float = 35.0

    def __post_init__(self) -> None:
        for name in ("mass_kg", "length_m", "beam_m", "draught_m", "p_max_w", "eta_q"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"vessel parameter {name} must be positive, got {value}")
        if not 0 <= self.wake < 1 or not 0 <= self.thrust_deduction < 1:
            raise ConfigError("wake and thrust deduction must be in [0, 1)")

    @property
    def effective_mass_kg(self) -> float:
        """Mass plus surge added mass, kg."""
        return self.mass_kg * (1.0 + self.added_mass)

    @property
    def block_coefficient(self) -> float:
        """True block coefficient ``m / (rho L B T)`` (0.904 for the study's vessel)."""
        return self.mass_kg / (self.rho_kg_m3 * self.length_m * self.beam_m * self.draught_m)

    @property
    def midship_area_m2(self) -> float:
        """Mid-ship section ``A_M = C_M B T``, m^2."""
        return self.midship_coefficient * self.beam_m * self.draught_m

    @property
    def disk_area_m2(self) -> float:
        """Propeller disk area, m^2."""
        return math.pi * self.propeller_diameter_m**2 / 4.0


class RiverGeometry(NamedTuple):
    """Rectangular river profile seen by a batch of vessels (arrays of one length; a pytree).

    Parameters
    ----------
    depth_below_keel_m
        Water depth under the keel, m.
    area_m2
        Wetted cross-section, m^2.
    stream_ms
        Stream along each vessel's direction of travel, m/s (negative going upstream).
    """

    depth_below_keel_m: np.ndarray
    area_m2: np.ndarray
    stream_ms: np.ndarray


def river_arrays(river: RiverGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The river's arrays in field order (depth below keel, cross-section, stream)."""
    return river.depth_below_keel_m, river.area_m2, river.stream_ms


MIN_KEEL_CLEARANCE_M = 0.3
"""Depth below keel used inside the resistance formulas is floored here (reference pitfall 6)."""
MIN_FRICTION_SPEED_MS = 0.05
"""Speed floor inside the friction line (its logarithms are singular at 0), m/s."""
BARRIER_START = 0.95
"""Share of the limit speed from which the smooth barrier resistance acts."""


def water_depth(vessel: VesselParams, depth_below_keel_m: np.ndarray) -> np.ndarray:
    """Water depth ``h = T + max(h_k, 0.3 m)``, m."""
    xp = namespace(depth_below_keel_m)
    return vessel.draught_m + xp.maximum(
        xp.asarray(depth_below_keel_m, float), MIN_KEEL_CLEARANCE_M
    )


def river_width(vessel: VesselParams, area_m2: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """Width of the rectangular profile ``w = A / h``, at least twice the beam, m."""
    xp = namespace(area_m2, depth_m)
    return xp.maximum(xp.asarray(area_m2, float) / depth_m, 2.0 * vessel.beam_m)


def effective_area(vessel: VesselParams, area_m2: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """Cross-section consistent with the guarded width, m^2."""
    return river_width(vessel, area_m2, depth_m) * depth_m


def limit_speed(vessel: VesselParams, area_m2: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """Schijf limit speed through the water, m/s.

    ``v_lim = sqrt(g h) [2 sin(arcsin(1 - A_M / A) / 3)]^1.5``; no subcritical return-current
    solution exists above it.
    """
    xp = namespace(area_m2, depth_m)
    blockage = xp.clip(
        vessel.midship_area_m2 / effective_area(vessel, area_m2, depth_m), 0.0, 0.999
    )
    return xp.sqrt(G * depth_m) * (2.0 * xp.sin(xp.arcsin(1.0 - blockage) / 3.0)) ** 1.5


def return_current(
    vessel: VesselParams,
    speed_through_water_ms: np.ndarray,
    area_m2: np.ndarray,
    depth_m: np.ndarray,
    iterations: int = 4,
    limit_speed_ms: np.ndarray | None = None,
) -> np.ndarray:
    """Schijf return-current speed ``u_b`` (m/s, same sign as ``v_r``), subcritical branch.

    Continuity ``v_r A = (v_r + u_b)(A - A_M - w dh)`` with Bernoulli's
    ``dh = ((v_r + u_b)^2 - v_r^2) / (2 g)``, solved by Newton's method from
    ``u_b = v_r A_M / (A - A_M)`` (the reference's fixed-point iteration converges slowly near
    the limit speed: 3 % off after 12 steps at 0.95 of it).
    Speeds above 0.99 of the limit speed are evaluated at 0.99 of it (the barrier in
    :func:`resistance` takes over there).
    """
    xp = namespace(speed_through_water_ms, area_m2, depth_m)
    area = effective_area(vessel, area_m2, depth_m)
    width = area / depth_m
    a_m = vessel.midship_area_m2
    v_lim = limit_speed(vessel, area_m2, depth_m) if limit_speed_ms is None else limit_speed_ms
    v = xp.minimum(xp.abs(xp.asarray(speed_through_water_ms, float)), 0.99 * v_lim)
    u = v * a_m / (area - a_m)
    # Newton on F(u) = (v + u)(A - A_M - w dh(u)) - v A, dh = (2 v u + u^2) / (2 g), from the
    # one-dimensional estimate (where F < 0). F is increasing and concave on the subcritical
    # branch, so the iterates rise monotonically to the subcritical root and never cross it
    for _ in range(iterations):
        total = v + u
        free = area - a_m - width * (2.0 * v * u + u * u) / (2.0 * G)
        f = total * free - v * area
        df = free - total * width * total / G
        u = xp.maximum(u - f / xp.maximum(df, 1e-9), 0.0)
    return xp.sign(speed_through_water_ms) * u


def thrust(
    vessel: VesselParams, power_w: np.ndarray, speed_through_water_ms: np.ndarray
) -> np.ndarray:
    """Effective propeller thrust ``T_eff = (1 - t) T`` from the actuator disk, N.

    Delivered power ``P_D = eta_transmission P``; advance speed ``v_a = max(v_r, 0)(1 - w)``.
    The slipstream speed ``u > v_a`` solves ``u^2 (u - v_a) = eta_q P_D / (2 rho A_p)``
    (Cardano's formula: one real root); ``T = 2 rho A_p u (u - v_a)``. Finite at ``v_r = 0``
    (bollard pull, about 90 kN at 1 MW), zero at zero power.
    """
    xp = namespace(power_w, speed_through_water_ms)
    power = xp.maximum(xp.asarray(power_w, float), 0.0)
    v_a = xp.maximum(xp.asarray(speed_through_water_ms, float), 0.0) * (1.0 - vessel.wake)
    k = (
        vessel.eta_q
        * vessel.eta_transmission
        * power
        / (2.0 * vessel.rho_kg_m3 * vessel.disk_area_m2)
    )
    # Cardano: with u = y + v_a / 3, y^3 + p y + q = 0, p = -v_a^2 / 3, q = -2 v_a^3 / 27 - k;
    # the discriminant (q/2)^2 + (p/3)^3 = k (v_a^3/27 + k/4) >= 0: one real root
    # y = cbrt(A) + cbrt(B), A, B = -q/2 +- sqrt(disc). B is a difference of nearly equal
    # numbers, so cbrt(B) is taken from cbrt(A) cbrt(B) = -p/3 = v_a^2 / 9 instead: written so,
    # the root has no cancellation and is the same to rounding under numpy and compiled JAX.
    third = v_a**3 / 27.0
    cbrt_a = xp.cbrt(third + k / 2.0 + xp.sqrt(k * (third + k / 4.0)))
    cbrt_b = xp.where(cbrt_a > 0, v_a * v_a / 9.0 / xp.where(cbrt_a > 0, cbrt_a, 1.0), 0.0)
    u = xp.maximum(cbrt_a + cbrt_b + v_a / 3.0, v_a)
    return (
        (1.0 - vessel.thrust_deduction)
        * 2.0
        * vessel.rho_kg_m3
        * vessel.disk_area_m2
        * u
        * (u - v_a)
    )


def power_for_thrust(
    vessel: VesselParams, thrust_n: np.ndarray, speed_through_water_ms: np.ndarray
) -> np.ndarray:
    """Engine power giving an effective thrust: the inverse of :func:`thrust`, W (>= 0).

    ``T = T_eff / (1 - t) = 2 rho A_p u (u - v_a)`` gives ``u = (v_a + sqrt(v_a^2 + 2 T /
    (rho A_p))) / 2`` and ``P = 2 rho A_p u^2 (u - v_a) / (eta_q eta_transmission)``. Negative
    thrust needs no power (there is no reverse): 0.
    """
    xp = namespace(thrust_n, speed_through_water_ms)
    wanted = xp.maximum(xp.asarray(thrust_n, float), 0.0) / (1.0 - vessel.thrust_deduction)
    v_a = xp.maximum(xp.asarray(speed_through_water_ms, float), 0.0) * (1.0 - vessel.wake)
    rho_a = vessel.rho_kg_m3 * vessel.disk_area_m2
    u = (v_a + xp.sqrt(v_a * v_a + 2.0 * wanted / rho_a)) / 2.0
    return 2.0 * rho_a * u * u * (u - v_a) / (vessel.eta_q * vessel.eta_transmission)


def friction_coefficient(
    vessel: VesselParams, speed_ms: np.ndarray, depth_below_keel_m: np.ndarray, depth_m: np.ndarray
) -> np.ndarray:
    """Friction coefficient with the shallow-water correction of Zeng et al. (2019).

    ``C_F = C_F0 + (C_Fsh - C_FK)(S_B / S)(V_B / v)^2`` with the ITTC-1957 line ``C_F0``, the
    shallow-water line ``C_Fsh``, Katsui's ``C_FK``, flat-bottom area ``S_B = L B`` and the
    bottom-flow speed ratio ``V_B / v = 0.4277 exp((h / T)^-0.07625)`` for ``h / T <= 4`` (1 in
    deep water; the jump at 4 is smoothed over ``h / T`` in [3.5, 4.5]).
    """
    xp = namespace(speed_ms, depth_below_keel_m, depth_m)
    v = xp.maximum(xp.abs(xp.asarray(speed_ms, float)), MIN_FRICTION_SPEED_MS)
    lg = xp.log10(v * vessel.length_m / vessel.nu_m2_s)
    c_f0 = 0.075 / (lg - 2.0) ** 2
    keel = xp.maximum(xp.asarray(depth_below_keel_m, float), MIN_KEEL_CLEARANCE_M)
    c_fsh = (
        0.08169
        / (lg - 1.717) ** 2
        * (1.0 + 0.003998 / (lg - 4.393) * (keel / vessel.length_m) ** -1.083)
    )
    c_fk = 0.0066577 / (lg - 4.3762) ** (0.042612 * lg + 0.56725)
    ratio = depth_m / vessel.draught_m
    shallow = 0.4277 * xp.exp(ratio**-0.07625)
    blend = xp.clip((ratio - 3.5) / 1.0, 0.0, 1.0)
    blend = blend * blend * (3.0 - 2.0 * blend)  # smoothstep
    vb_over_v = (1.0 - blend) * shallow + blend * 1.0
    s_b = vessel.length_m * vessel.beam_m
    return c_f0 + (c_fsh - c_fk) * (s_b / vessel.wetted_surface_m2) * vb_over_v**2


def viscous_resistance(
    vessel: VesselParams,
    effective_speed_ms: np.ndarray,
    depth_below_keel_m: np.ndarray,
    depth_m: np.ndarray,
) -> np.ndarray:
    """Viscous resistance ``W_hull`` at ``v_e = v_r + u_b``, N (sign of ``v_e``).

    ``1/2 rho v_e |v_e| [S C_F (1 + k1) + S_app (1 + k2) C_F + S C_A]``.
    """
    xp = namespace(effective_speed_ms, depth_below_keel_m, depth_m)
    v_e = xp.asarray(effective_speed_ms, float)
    c_f = friction_coefficient(vessel, v_e, depth_below_keel_m, depth_m)
    s = vessel.wetted_surface_m2
    area_term = (
        s * c_f * vessel.form_factor
        + s * vessel.appendage_share * vessel.appendage_form_factor * c_f
        + s * vessel.correlation_allowance
    )
    return 0.5 * vessel.rho_kg_m3 * v_e * xp.abs(v_e) * area_term


# Karpov's shallow-water speed factor alpha(F_h) per band of h/T: polynomial fits of his chart
# (coefficients highest power first), as used in public inland-ship energy models. Low branch
# for F_h <= 0.4, high branch above; alpha is interpolated linearly in h/T between the bands.
_KARPOV_BANDS = np.array([1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
_KARPOV_LOW = [
    [0.0, 0.0, 0.0, -4e-12, -0.2143, -0.0643, 0.9997],
    [0.0, 0.0, 0.0, -0.8333, 0.25, -0.0167, 1.0],
    [0.0, 0.0, -1.25, 0.5833, -0.0375, -0.0108, 1.0],
] + [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 9
_KARPOV_HIGH = [
    [-0.9274, 9.5953, -37.197, 69.666, -65.391, 28.025, -3.4143],
    [2.2152, -11.852, 21.499, -12.174, -4.7873, 5.8662, -0.2652],
    [1.2205, -5.4999, 5.7966, 6.6491, -16.123, 9.2016, -0.6342],
    [-0.4085, 4.534, -18.443, 35.744, -34.381, 15.042, -1.3807],
    [0.4078, -0.919, -3.8292, 15.738, -19.766, 9.7466, -0.6409],
    [0.3067, -0.3404, -5.0511, 16.892, -20.265, 9.9002, -0.6712],
    [0.3212, -0.3559, -5.1056, 16.926, -20.253, 10.013, -0.7196],
    [0.9252, -4.2574, 5.0363, 3.3282, -10.367, 6.3993, -0.2074],
    [0.8442, -4.0261, 5.313, 1.6442, -8.1848, 5.3209, -0.0267],
    [0.1211, 0.628, -6.5106, 16.7, -18.267, 8.7077, -0.4745],
]
# the two deepest bands are 1 below F_h = 0.6 and follow these fits above it
_KARPOV_DEEP = [
    [-6.4069, 47.308, -141.93, 220.23, -185.05, 79.25, -12.484],
    [-6.0727, 44.97, -135.21, 210.13, -176.72, 75.728, -11.893],
]
MAX_KARPOV_FROUDE = 0.9
"""Depth Froude number at which Karpov's factor is capped (the fits behave only to about 1)."""


_LOW = np.array(_KARPOV_LOW)
_HIGH = np.array([*_KARPOV_HIGH, *_KARPOV_DEEP])
_DEEP_FROM_BAND = 10  # bands at and above this index are 1 below F_h = 0.6


def _constant(xp: ModuleType, name: str) -> Any:
    """The Karpov ``bands`` or the flattened ``table`` as an array of ``xp``.

    Under ``jit`` the array is a constant of the compiled program, embedded when traced.
    """
    values = _KARPOV_BANDS if name == "bands" else _KARPOV_TABLE
    values = values.ravel()  # the table flattened, band-major
    return values if xp is np else xp.asarray(values)


def _horner(coefficients: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Evaluate per-row polynomials (rows of ``coefficients``, highest power first) at ``x``."""
    out = coefficients[:, 0].copy()
    for k in range(1, coefficients.shape[1]):
        out = out * x + coefficients[:, k]
    return out


def _band_alpha(band: np.ndarray, fh: np.ndarray) -> np.ndarray:
    """Karpov's alpha of one band per element."""
    low = _horner(_LOW[band], fh)
    high = _horner(_HIGH[band], fh)
    high = np.where((band >= _DEEP_FROM_BAND) & (fh < 0.6), 1.0, high)
    return np.where(fh <= 0.4, low, high)


def karpov_alpha_exact(depth_froude: np.ndarray, depth_over_draught: np.ndarray) -> np.ndarray:
    """Karpov's speed factor from the band polynomials (interpolated linearly in ``h / T``).

    Only the two bands around each ``h / T`` are evaluated; ``F_h`` is capped at 0.9. This is
    the reference for :func:`karpov_alpha`, which reads the same values from a table.
    """
    fh = np.minimum(np.maximum(np.asarray(depth_froude, float), 0.0), MAX_KARPOV_FROUDE)
    shape = fh.shape
    fh = fh.ravel()
    ratio = np.broadcast_to(np.asarray(depth_over_draught, float), shape).ravel()
    lower, w = _band_position(ratio)
    alpha = (1 - w) * _band_alpha(lower, fh) + w * _band_alpha(lower + 1, fh)
    return np.minimum(np.maximum(alpha, 0.3), 1.2).reshape(shape)


def _band_position(
    depth_over_draught: np.ndarray, xp: ModuleType = np
) -> tuple[np.ndarray, np.ndarray]:
    """Lower band index and interpolation weight of each ``h / T``."""
    bands = _constant(xp, "bands")
    ratio = xp.minimum(xp.maximum(depth_over_draught, _KARPOV_BANDS[0]), _KARPOV_BANDS[-1])
    # under jit, the same count as one fusable comparison (searchsorted is a loop there)
    below = np.searchsorted(bands, ratio) if xp is np else (bands < ratio[..., None]).sum(axis=-1)
    upper = xp.clip(below, 1, len(_KARPOV_BANDS) - 1)
    lower = upper - 1
    return lower, (ratio - bands[lower]) / (bands[upper] - bands[lower])


KARPOV_TABLE_STEP = 0.0025
"""Depth Froude number step of the tabulated Karpov factor."""
_KARPOV_FH = np.arange(0.0, MAX_KARPOV_FROUDE + KARPOV_TABLE_STEP / 2, KARPOV_TABLE_STEP)
_KARPOV_TABLE = np.stack(
    [karpov_alpha_exact(_KARPOV_FH, np.full(_KARPOV_FH.shape, band)) for band in _KARPOV_BANDS]
)  # (bands, F_h)


def karpov_alpha(depth_froude: np.ndarray, depth_over_draught: np.ndarray) -> np.ndarray:
    """Karpov's speed factor ``alpha`` (``v_Karpov = v / alpha``), from a table.

    Bilinear in (band of ``h / T``, ``F_h``) over the band polynomials tabulated every 0.0025
    of ``F_h`` (:func:`karpov_alpha_exact` gives the same to about 1e-4, except within one
    table step of the jump between Karpov's low and high branches at ``F_h = 0.4``, which the
    table smooths).
    """
    xp = namespace(depth_froude, depth_over_draught)
    fh = xp.minimum(xp.maximum(xp.asarray(depth_froude, float), 0.0), MAX_KARPOV_FROUDE)
    # the band position depends on h / T only: found once per value, then broadcast
    lower, w = _band_position(xp.asarray(depth_over_draught, float), xp)
    lower = xp.broadcast_to(lower, fh.shape)
    w = xp.broadcast_to(w, fh.shape)
    position = fh / KARPOV_TABLE_STEP
    j = xp.minimum(position.astype(xp.int64), len(_KARPOV_FH) - 2)
    u = position - j
    # bilinear on the flattened table: four 1-d takes (cheaper than 2-d fancy indexing)
    table = _constant(xp, "table")
    width = len(_KARPOV_FH)
    at = lower * width + j

    def value(index: Any) -> Any:
        return xp.take(table, index, mode="clip")  # in bounds by construction

    at_lower = (1 - u) * value(at) + u * value(at + 1)
    at_upper = (1 - u) * value(at + width) + u * value(at + width + 1)
    return (1 - w) * at_lower + w * at_upper


@dataclass(frozen=True)
class _HoltropShape:
    """Speed-independent Holtrop-Mennen wave-resistance coefficients of a vessel."""

    c1c2c5_weight_n: float
    m1: float
    lambda_: float
    c15: float

    @staticmethod
    def of(vessel: VesselParams) -> _HoltropShape:
        length, beam, draught = vessel.length_m, vessel.beam_m, vessel.draught_m
        c_b = vessel.hull_block_coefficient
        c_p = c_b / vessel.midship_coefficient
        volume = c_b * length * beam * draught
        lcb = vessel.lcb_percent
        l_r = length * (1 - c_p + 0.06 * c_p * lcb / (4 * c_p - 1))
        i_e = 1 + 89 * math.exp(
            -((length / beam) ** 0.80856)
            * (1 - vessel.waterplane_coefficient) ** 0.30484
            * (1 - c_p - 0.0225 * lcb) ** 0.6367
            * (l_r / beam) ** 0.34574
            * (100 * volume / length**3) ** 0.16302
        )
        b_l = beam / length
        c7 = 0.229577 * b_l**0.33333 if b_l < 0.11 else (b_l if b_l < 0.25 else 0.5 - 0.0625 / b_l)
        c1 = 2223105 * c7**3.78613 * (draught / beam) ** 1.07961 * (90 - i_e) ** -1.37565
        c16 = (
            8.07981 * c_p - 13.8673 * c_p**2 + 6.984388 * c_p**3
            if c_p < 0.8
            else 1.73014 - 0.7067 * c_p
        )
        m1 = (
            0.0140407 * length / draught
            - 1.75254 * volume ** (1 / 3) / length
            - 4.79323 * b_l
            - c16
        )
        slenderness = length**3 / volume
        if slenderness < 512:
            c15 = -1.69385
        elif slenderness < 1726.91:
            c15 = -1.69385 + (length / volume ** (1 / 3) - 8.0) / 2.36
        else:
            c15 = 0.0
        lam = 1.446 * c_p - 0.03 * length / beam if length / beam < 12 else 1.446 * c_p - 0.36
        # no bulb (c2 = 1) and a dry transom (c5 = 1)
        return _HoltropShape(c1 * volume * vessel.rho_kg_m3 * G, m1, lam, c15)


ENVELOPE_FRACTIONS = np.array([0.6, 0.7, 0.8, 0.9, 1.0])
"""Speed fractions over which the monotone envelope of the wave resistance is taken."""


def wave_resistance(
    vessel: VesselParams, effective_speed_ms: np.ndarray, depth_m: np.ndarray
) -> np.ndarray:
    """Holtrop-Mennen wave resistance at the Karpov-corrected speed, N (sign of ``v_e``).

    ``R_W = c1 c2 c5 nabla rho g exp(m1 Fn^-0.9 + m4 cos(lambda Fn^-2))`` with
    ``Fn = v_K / sqrt(g L)``, ``v_K = |v_e| / alpha(F_h, h / T)`` and
    ``m4 = 0.4 c15 exp(-0.034 Fn^-3.29)``. The Karpov hump makes it non-monotone in speed, so
    the value returned is the envelope: the largest value at or below the speed (taken over
    :data:`ENVELOPE_FRACTIONS` of it, all in one vectorised pass).
    """
    xp = namespace(effective_speed_ms, depth_m)
    shape = _holtrop_shape(vessel)
    v_e = xp.asarray(effective_speed_ms, float)
    v = xp.abs(v_e)[..., None] * ENVELOPE_FRACTIONS  # (..., k)
    depth = xp.broadcast_to(xp.asarray(depth_m, float), v_e.shape)[..., None]
    froude_h = v / xp.sqrt(G * depth)
    v_k = v / karpov_alpha(froude_h, depth / vessel.draught_m)
    fn = xp.maximum(v_k / math.sqrt(G * vessel.length_m), 1e-3)
    log_fn = xp.log(fn)  # the powers of Fn through one logarithm
    m4 = 0.4 * shape.c15 * xp.exp(-0.034 * xp.exp(-3.29 * log_fn))
    exponent = shape.m1 * xp.exp(-0.9 * log_fn) + m4 * xp.cos(shape.lambda_ / (fn * fn))
    envelope = (shape.c1c2c5_weight_n * xp.exp(xp.minimum(exponent, 5.0))).max(axis=-1)
    return xp.sign(v_e) * envelope


@functools.lru_cache(maxsize=16)
def _holtrop_shape(vessel: VesselParams) -> _HoltropShape:
    return _HoltropShape.of(vessel)


def surface_slope_force(
    vessel: VesselParams, stream_ms: np.ndarray, area_m2: np.ndarray, depth_m: np.ndarray
) -> np.ndarray:
    """Resistance from the water-surface slope ``W_g = -m g I_s``, N.

    Manning-Strickler slope ``I_s = v_str |v_str| / (k_St^2 R_h^(4/3))`` with hydraulic radius
    ``R_h = A / (w + 2 h)``. Negative (a push) when travelling with the stream.
    """
    xp = namespace(stream_ms, area_m2, depth_m)
    width = river_width(vessel, area_m2, depth_m)
    area = width * depth_m
    r_h = area / (width + 2.0 * depth_m)
    v_str = xp.asarray(stream_ms, float)
    slope = v_str * xp.abs(v_str) / (vessel.strickler_m13_s**2 * r_h ** (4.0 / 3.0))
    return -vessel.mass_kg * G * slope


def squat(
    vessel: VesselParams,
    speed_through_water_ms: np.ndarray,
    area_m2: np.ndarray,
    depth_m: np.ndarray,
) -> np.ndarray:
    """Barrass squat, m: ``C_B (A_M / A)^0.81 (1.94 v_r)^2.08 / 20`` (``1.94 v_r`` in knots)."""
    xp = namespace(speed_through_water_ms, area_m2, depth_m)
    v_kn = 1.94 * xp.abs(xp.asarray(speed_through_water_ms, float))
    return _squat_per_knot_power(vessel, area_m2, depth_m) * v_kn**2.08


def _squat_per_knot_power(
    vessel: VesselParams, area_m2: np.ndarray, depth_m: np.ndarray
) -> np.ndarray:
    """Barrass's ``C_B (A_M / A)^0.81 / 20``: the squat (m) per knot to the power 2.08."""
    blockage = vessel.midship_area_m2 / effective_area(vessel, area_m2, depth_m)
    return vessel.block_coefficient * blockage**0.81 / 20.0


def squat_speed_ms(
    vessel: VesselParams, squat_m: np.ndarray, area_m2: np.ndarray, depth_m: np.ndarray
) -> np.ndarray:
    """The speed through the water at which :func:`squat` is ``squat_m``, m/s (its inverse).

    Parameters
    ----------
    vessel
        The vessel.
    squat_m
        Squat, m (>= 0).
    area_m2
        River cross-section, m^2.
    depth_m
        Water depth, m.
    """
    xp = namespace(squat_m, area_m2, depth_m)
    knots = xp.asarray(squat_m, float) / _squat_per_knot_power(vessel, area_m2, depth_m)
    return xp.maximum(knots, 0.0) ** (1.0 / 2.08) / 1.94


def resistance(
    vessel: VesselParams, speed_through_water_ms: np.ndarray, river: RiverGeometry
) -> dict[str, np.ndarray]:
    """All resistance terms for a batch, N.

    Returns
    -------
    dict
        ``hull`` (viscous), ``wave``, ``slope`` (surface slope, negative = push), ``barrier``
        (the smooth, steep resistance above 0.95 of the limit speed), ``total`` and the
        ``return_current_ms``, ``limit_speed_ms``, ``depth_m`` used.
    """
    xp = namespace(speed_through_water_ms, *river_arrays(river))
    depth = water_depth(vessel, river.depth_below_keel_m)
    v_r = xp.asarray(speed_through_water_ms, float)
    v_lim = limit_speed(vessel, river.area_m2, depth)
    u_b = return_current(vessel, v_r, river.area_m2, depth, limit_speed_ms=v_lim)
    v_e = v_r + u_b
    hull = viscous_resistance(vessel, v_e, river.depth_below_keel_m, depth)
    wave = wave_resistance(vessel, v_e, depth)
    slope = surface_slope_force(vessel, river.stream_ms, river.area_m2, depth)
    excess = xp.maximum(xp.abs(v_r) / v_lim - BARRIER_START, 0.0) / (1.0 - BARRIER_START)
    barrier = xp.sign(v_r) * vessel.effective_mass_kg * 0.5 * excess**2  # 0.5 m/s^2 at v_lim
    return {
        "hull": hull,
        "wave": wave,
        "slope": slope,
        "barrier": barrier,
        "total": hull + wave + slope + barrier,
        "return_current_ms": u_b,
        "limit_speed_ms": v_lim,
        "depth_m": depth,
    }


def power_for_acceleration(
    vessel: VesselParams,
    acceleration_ms2: np.ndarray,
    speed_ms: np.ndarray,
    river: RiverGeometry,
    resistance_n: np.ndarray | None = None,
) -> np.ndarray:
    """Inverse dynamics: the engine power giving ``acceleration_ms2`` (m/s^2) now, W.

    The thrust is ``m_eff a`` plus the resistance at the speed through the water
    (``speed_ms`` over ground minus the stream); :func:`power_for_thrust` turns it into
    power, clipped to ``[0, P_max]``. With ``a = 0`` this is the power that holds the speed.

    Parameters
    ----------
    vessel
        The vessel.
    acceleration_ms2
        Acceleration over ground asked for, m/s^2.
    speed_ms
        Speed over ground, m/s.
    river
        The river at the vessel.
    resistance_n
        :func:`resistance`'s ``total`` at this speed through the water in this river, N,
        where the caller has it already (``None``: evaluated here).
    """
    xp = namespace(acceleration_ms2, speed_ms, *river_arrays(river))
    through_water = xp.asarray(speed_ms, float) - river.stream_ms
    if resistance_n is None:
        resistance_n = resistance(vessel, through_water, river)["total"]
    needed = vessel.effective_mass_kg * xp.asarray(acceleration_ms2, float) + resistance_n
    return xp.clip(power_for_thrust(vessel, needed, through_water), 0.0, vessel.p_max_w)


def acceleration(
    vessel: VesselParams,
    power_w: np.ndarray,
    speed_ms: np.ndarray,
    river: RiverGeometry,
    resistance_n: np.ndarray | None = None,
) -> np.ndarray:
    """``dv/dt = (T_eff - W_hull - W_hyd - W_g) / m_eff`` of ground speed ``v``, m/s^2.

    Parameters
    ----------
    vessel
        The vessel.
    power_w
        Engine power, W.
    speed_ms
        Speed over ground, m/s.
    river
        The river at the vessel.
    resistance_n
        :func:`resistance`'s ``total`` at this speed through the water in this river, N,
        where the caller has it already (``None``: evaluated here).
    """
    xp = namespace(power_w, speed_ms, *river_arrays(river))
    v_r = xp.asarray(speed_ms, float) - river.stream_ms
    if resistance_n is None:
        resistance_n = resistance(vessel, v_r, river)["total"]
    return (thrust(vessel, power_w, v_r) - resistance_n) / vessel.effective_mass_kg


def step(
    vessel: VesselParams,
    power_w: np.ndarray,
    speed_ms: np.ndarray,
    position_m: np.ndarray,
    river: RiverGeometry,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One integration step (Euler for speed, ballistic for position, as in the study).

    Near the limit speed the system is stiff; where ``v_r`` exceeds 0.85 of it the speed step
    is semi-implicit, ``v += dt F / (m_eff + dt dR/dv)`` with ``dR/dv`` by finite difference.

    Returns
    -------
    speed_ms, position_m, acceleration_ms2
        Ground speed (m/s) and position (m) after the step, and the acceleration used (m/s^2).
    """
    xp = namespace(power_w, speed_ms, position_m, *river_arrays(river))
    v = xp.asarray(speed_ms, float)
    v_r = v - river.stream_ms
    terms = resistance(vessel, v_r, river)
    force = thrust(vessel, power_w, v_r) - terms["total"]
    accel = force / vessel.effective_mass_kg
    stiff = xp.abs(v_r) > 0.85 * terms["limit_speed_ms"]
    power = xp.broadcast_to(xp.asarray(power_w, float), v.shape)

    def semi_implicit(power, v_r, depth_below_keel, area, stream, total, force):
        """The semi-implicit acceleration, elementwise."""
        dv = 1e-3
        r_plus = resistance(vessel, v_r + dv, RiverGeometry(depth_below_keel, area, stream))
        t_plus = thrust(vessel, power, v_r + dv)
        net_now = total - thrust(vessel, power, v_r)
        d_net = xp.maximum(((r_plus["total"] - t_plus) - net_now) / dv, 0.0)
        return force / (vessel.effective_mass_kg + dt_s * d_net)

    accel = where_computed(
        xp,
        stiff,
        semi_implicit,
        (power, v_r, *river_arrays(river), terms["total"], force),
        accel,
    )
    new_v = v + accel * dt_s
    new_x = xp.asarray(position_m, float) + (v + new_v) * dt_s / 2.0
    return new_v, new_x, accel


def steady_speed(vessel: VesselParams, power_w: float, river: RiverGeometry) -> np.ndarray:
    """Speed through the water at which thrust balances resistance, m/s (bisection).

    ``river.stream_ms`` is ignored for the balance (it enters only through the slope force,
    which is included); the result is the speed through the water.
    """
    xp = namespace(*river_arrays(river))
    low = xp.zeros_like(xp.asarray(river.area_m2, float))
    depth = water_depth(vessel, river.depth_below_keel_m)
    high = 0.999 * limit_speed(vessel, river.area_m2, depth)
    for _ in range(60):
        mid = (low + high) / 2
        net = thrust(vessel, power_w, mid) - resistance(vessel, mid, river)["total"]
        low = xp.where(net > 0, mid, low)
        high = xp.where(net > 0, high, mid)
    return (low + high) / 2


COAST_LEADER_FLOOR_MS = 0.5
"""Leader speed through the water below which :func:`coasting_closing_m` takes this, m/s."""
COAST_NODES = 8
"""Gauss-Legendre nodes of :func:`coasting_closing_m`'s integral over speed."""
_COAST_X, _COAST_W = np.polynomial.legendre.leggauss(COAST_NODES)


def coasting_closing_m(
    vessel: VesselParams,
    speed_ms: np.ndarray,
    leader_speed_ms: np.ndarray,
    river: RiverGeometry,
    leader_floor_ms: float = 0.0,
) -> np.ndarray:
    """How far a follower closes on its leader if it cut its power now and coasted, m.

    The leader holds its speed and the river stays as it is at the follower; the follower
    coasts at zero power until it is down to the leader's speed through the water. The
    distance closed is the integral over the follower's speed through the water ``u``::

        D = integral from u_L to u_0 of (u - u_L) / d(u) du

    with ``d(u)`` the coasting deceleration (:func:`acceleration` at zero power: depth,
    cross-section, slope force and the limit-speed barrier count), by
    :data:`COAST_NODES`-point Gauss-Legendre quadrature (within about 1 % of a 1 s integration
    of :func:`step`, tested). From 6 to 3 m/s in deep water about 240 m are closed over about
    200 s. Zero where the follower is not faster than its leader through the water.

    With ``leader_floor_ms`` the leader is not taken to hold its speed but to cut its power
    now too and coast as the follower does (a vessel like it, in the river at the follower)
    down to ``u_F = leader_floor_ms`` through the water, where it holds (a leader already
    slower holds its speed: ``u_F = u_L``). Both then follow one coasting curve, the follower
    the time ``integral from u_L to u_0 of du / d(u)`` behind, and the distance closed until
    the follower is down to ``u_F`` is::

        D = integral from u_L to u_0 of (u - u_F) / d(u) du

    more than behind a leader holding its speed by ``(u_L - u_F)`` times that time lag. Equal
    speeds close nothing, whatever the floor.

    Parameters
    ----------
    vessel
        The follower.
    speed_ms, leader_speed_ms
        Follower and leader speed over ground, m/s.
    river
        The river at the follower (its stream also carries the leader).
    leader_floor_ms
        Speed through the water a coasting leader slows to, m/s (0: a leader holding its
        speed).

    Returns
    -------
    numpy.ndarray
        Distance closed, m (>= 0).
    """
    xp = namespace(speed_ms, leader_speed_ms, *river_arrays(river))
    speed = xp.asarray(speed_ms, float)
    u_0 = speed - river.stream_ms
    u_l = xp.maximum(xp.asarray(leader_speed_ms, float) - river.stream_ms, COAST_LEADER_FLOOR_MS)
    u_ref = xp.minimum(u_l, max(leader_floor_ms, COAST_LEADER_FLOOR_MS)) if leader_floor_ms else u_l
    closing = u_0 > u_l
    half = xp.where(closing, (u_0 - u_l) / 2.0, 0.0)
    on_nodes = (-1,) + (1,) * xp.ndim(half)  # the nodes along a new leading axis: one call
    u = u_l + half * (1.0 + xp.reshape(xp.asarray(_COAST_X), on_nodes))
    decel = -acceleration(vessel, xp.zeros_like(u), u + river.stream_ms, river)
    weights = xp.reshape(xp.asarray(_COAST_W), on_nodes)
    weighted = weights * (u - u_ref) / xp.maximum(decel, 1e-6)
    return xp.where(closing, xp.sum(weighted, axis=0) * half, 0.0)
