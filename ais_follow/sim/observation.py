"""What a follower senses, and the one definition of the policy's observation vector.

The :class:`ObservationSpec` is stored in every ``policy.json``, so a policy folder says
itself which observations it takes and how they are scaled; the training environment, the
RL controller of validation and the ONNX export all build observations from it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.errors import ConfigError
from ais_follow.sim import dynamics

if TYPE_CHECKING:
    from ais_follow.sim.simulator import EnvConfig

STUDY_OBSERVATIONS = (
    "speed",
    "power",
    "gap",
    "relative_speed",
    "depth_below_keel",
    "cross_section",
    "stream",
)
"""The study's seven observations, in order (see :meth:`ObservationSpec.build`)."""
TIME_GAP = "time_gap"
"""The optional eighth observation (not in the study)."""
TIME_GAP_OBSERVATION_MAX = 5.0
"""Upper clip of the time-gap observation (``T / t_scale_s``)."""
COAST_GAP = "coast_gap"
"""The optional observation of the gap left after coasting (not in the study)."""
COAST_GAP_OBSERVATION_RANGE = (-2.0, 5.0)
"""Clip of the coast-gap observation (``coast gap / g_scale``)."""
LEADER_ACCELERATION = "leader_acceleration"
"""The optional observation of the leader's acceleration over ground (not in the study)."""
LEADER_ACCELERATION_OBSERVATION_RANGE = (-5.0, 5.0)
"""Clip of the leader-acceleration observation (``acceleration / accel_scale``)."""
EXTRA_OBSERVATIONS = (TIME_GAP, COAST_GAP, LEADER_ACCELERATION)
"""Observations a policy may add after the study's seven, in this order."""


def coast_gap_m(vessel: dynamics.VesselParams, state: FollowerState) -> np.ndarray:
    """The gap that would be left if the follower cut its power now and coasted, m.

    ``gap - D`` with ``D`` the distance it closes meanwhile on a leader holding its speed
    (:func:`ais_follow.sim.dynamics.coasting_closing_m`); the gap itself where it is not
    closing. Negative: cutting the power now is too late for a leader that holds its speed.

    Parameters
    ----------
    vessel
        The follower.
    state
        What it senses.
    """
    closing = dynamics.coasting_closing_m(
        vessel, state.speed_ms, state.leader_speed_ms, state.river
    )
    return state.gap_m - closing


@dataclass(frozen=True)
class FollowerState:
    """What a follower senses (arrays of one length; SI units).

    Parameters
    ----------
    speed_ms
        Speed over ground, m/s.
    power_w
        Current engine power, W.
    gap_m
        Bow-to-stern gap to the leader, m.
    leader_speed_ms
        Leader speed over ground, m/s.
    depth_below_keel_m, cross_section_m2, stream_ms
        River at the follower (stream along its direction of travel, m/s).
    leader_accel_ms2
        The leader's change of speed over ground in the last step over the step, m/s^2
        (``None`` where not sensed; needed only by :data:`LEADER_ACCELERATION`).
    leader_accel_filtered_ms2
        The leader's acceleration over ground low-pass filtered
        (:func:`ais_follow.sim.simulator.filtered_leader_accel_ms2`), m/s^2 (``None`` where not
        kept; needed only by a coast guard that reads the leader's slowing from it).
    """

    speed_ms: np.ndarray
    power_w: np.ndarray
    gap_m: np.ndarray
    leader_speed_ms: np.ndarray
    depth_below_keel_m: np.ndarray
    cross_section_m2: np.ndarray
    stream_ms: np.ndarray
    leader_accel_ms2: np.ndarray | None = None
    leader_accel_filtered_ms2: np.ndarray | None = None

    @property
    def river(self) -> dynamics.RiverGeometry:
        """The river at the followers, as the dynamics take it."""
        return dynamics.RiverGeometry(
            self.depth_below_keel_m, self.cross_section_m2, self.stream_ms
        )


@dataclass(frozen=True)
class ObservationSpec:
    """The observation vector of a policy: which quantities, in which order, at which scales.

    Parameters
    ----------
    names
        :data:`STUDY_OBSERVATIONS`, optionally followed by some of
        :data:`EXTRA_OBSERVATIONS` in their order.
    v_scale_ms, p_max_w, g_scale_m, h_scale_m, a_scale_m2
        Scales of speed (m/s), power (W), gap (m), depth below keel (m), cross-section (m^2).
    t_scale_s
        Scale of the time gap, s (used only with :data:`TIME_GAP`).
    vessel
        The follower whose coasting :data:`COAST_GAP` predicts (needed only with it).
    accel_scale_ms2
        Scale of the leader's acceleration, m/s^2 (used only with
        :data:`LEADER_ACCELERATION`).
    """

    names: tuple[str, ...]
    v_scale_ms: float
    p_max_w: float
    g_scale_m: float
    h_scale_m: float
    a_scale_m2: float
    t_scale_s: float | None = None
    vessel: dynamics.VesselParams | None = None
    accel_scale_ms2: float | None = None

    def __post_init__(self) -> None:
        names = tuple(self.names)
        extras = names[len(STUDY_OBSERVATIONS) :]
        if (
            names[: len(STUDY_OBSERVATIONS)] != STUDY_OBSERVATIONS
            or len(set(extras)) != len(extras)
            or list(extras) != [e for e in EXTRA_OBSERVATIONS if e in extras]
        ):
            raise ConfigError(
                f"observation names must be {list(STUDY_OBSERVATIONS)}, optionally followed by "
                f"some of {list(EXTRA_OBSERVATIONS)} in that order; got {list(self.names)}"
            )
        if COAST_GAP in names and not isinstance(self.vessel, dynamics.VesselParams):
            raise ConfigError(f"the {COAST_GAP!r} observation needs the follower's vessel")
        scales = [self.v_scale_ms, self.p_max_w, self.g_scale_m, self.h_scale_m, self.a_scale_m2]
        if self.time_gap:
            scales.append(self.t_scale_s)
        if self.leader_acceleration:
            scales.append(self.accel_scale_ms2)
        if not all(isinstance(s, int | float) and np.isfinite(s) and s > 0 for s in scales):
            raise ConfigError(f"observation scales must be positive numbers, got {self}")

    @property
    def size(self) -> int:
        """Number of observations."""
        return len(self.names)

    @property
    def time_gap(self) -> bool:
        """Whether the time gap is observed."""
        return TIME_GAP in self.names

    @property
    def coast_gap(self) -> bool:
        """Whether the coast gap is observed."""
        return COAST_GAP in self.names

    @property
    def leader_acceleration(self) -> bool:
        """Whether the leader's acceleration is observed."""
        return LEADER_ACCELERATION in self.names

    @classmethod
    def from_env(cls, config: EnvConfig) -> ObservationSpec:
        """The observations of a training environment."""
        with_time_gap = config.time_gap_observation
        with_coast_gap = config.coast_gap_observation
        with_accel = config.leader_accel_observation
        return cls(
            names=(
                *STUDY_OBSERVATIONS,
                *((TIME_GAP,) if with_time_gap else ()),
                *((COAST_GAP,) if with_coast_gap else ()),
                *((LEADER_ACCELERATION,) if with_accel else ()),
            ),
            v_scale_ms=config.v_scale_ms,
            p_max_w=config.vessel.p_max_w,
            g_scale_m=config.g_scale_m,
            h_scale_m=config.h_scale_m,
            a_scale_m2=config.a_scale_m2,
            t_scale_s=config.t_scale_s if with_time_gap else None,
            vessel=config.vessel if with_coast_gap else None,
            accel_scale_ms2=config.accel_scale_ms2 if with_accel else None,
        )

    def to_json(self) -> dict[str, Any]:
        """The ``observation`` block of ``policy.json``."""
        scales = {
            "v_scale_ms": self.v_scale_ms,
            "p_max_w": self.p_max_w,
            "g_scale_m": self.g_scale_m,
            "h_scale_m": self.h_scale_m,
            "a_scale_m2": self.a_scale_m2,
        }
        if self.time_gap:
            scales["t_scale_s"] = self.t_scale_s
        if self.leader_acceleration:
            scales["accel_scale_ms2"] = self.accel_scale_ms2
        block: dict[str, Any] = {"names": list(self.names), "scales": scales}
        if self.coast_gap:
            assert self.vessel is not None
            block["vessel"] = asdict(self.vessel)
        return block

    @classmethod
    def from_json(cls, block: Any, where: str) -> ObservationSpec:
        """Read the ``observation`` block of a ``policy.json`` (errors name ``where``)."""
        try:
            names, scales = tuple(block["names"]), dict(block["scales"])
            vessel = block.get("vessel")
            if vessel is not None:
                vessel = dynamics.VesselParams(**dict(vessel))
            return cls(names=names, **scales, vessel=vessel)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"{where}: 'observation' needs 'names' and 'scales' "
                "(v_scale_ms, p_max_w, g_scale_m, h_scale_m, a_scale_m2[, t_scale_s]"
                "[, accel_scale_ms2]), and "
                "'vessel' with the coast gap"
            ) from exc
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc

    def build(self, state: FollowerState) -> np.ndarray:
        """Normalised observations ``(n, size)``, float32, from physical state.

        In order: speed over ground / v_scale, power / P_max, gap / g_scale, (speed - leader
        speed) / v_scale, depth below keel / h_scale, cross-section / A_scale, stream /
        v_scale; with the time gap, ``gap / v_through_water`` over ``t_scale_s`` clipped to
        [0, 5] (5 where the speed through the water is not positive); with the coast gap,
        :func:`coast_gap_m` over ``g_scale`` clipped to :data:`COAST_GAP_OBSERVATION_RANGE`;
        with the leader's acceleration, it over ``accel_scale_ms2`` clipped to
        :data:`LEADER_ACCELERATION_OBSERVATION_RANGE`.

        Raises
        ------
        ValueError
            Where the leader's acceleration is observed but ``state`` does not carry it.
        """
        xp = namespace(*vars(state).values())
        v = xp.asarray(state.speed_ms, float)
        gap = xp.asarray(state.gap_m, float)
        columns = [
            v / self.v_scale_ms,
            xp.asarray(state.power_w, float) / self.p_max_w,
            gap / self.g_scale_m,
            (v - xp.asarray(state.leader_speed_ms, float)) / self.v_scale_ms,
            xp.asarray(state.depth_below_keel_m, float) / self.h_scale_m,
            xp.asarray(state.cross_section_m2, float) / self.a_scale_m2,
            xp.asarray(state.stream_ms, float) / self.v_scale_ms,
        ]
        if self.time_gap:
            assert self.t_scale_s is not None
            through_water = v - xp.asarray(state.stream_ms, float)
            moving = through_water > 0
            time_gap = xp.where(moving, gap / xp.where(moving, through_water, 1.0), xp.inf)
            columns.append(xp.clip(time_gap / self.t_scale_s, 0.0, TIME_GAP_OBSERVATION_MAX))
        if self.coast_gap:
            assert self.vessel is not None
            low, high = COAST_GAP_OBSERVATION_RANGE
            columns.append(xp.clip(coast_gap_m(self.vessel, state) / self.g_scale_m, low, high))
        if self.leader_acceleration:
            assert self.accel_scale_ms2 is not None
            if state.leader_accel_ms2 is None:
                raise ValueError(
                    "this policy observes the leader's acceleration; the state does not carry it"
                )
            low, high = LEADER_ACCELERATION_OBSERVATION_RANGE
            accel = xp.asarray(state.leader_accel_ms2, float) / self.accel_scale_ms2
            columns.append(xp.clip(accel, low, high))
        return xp.stack([xp.atleast_1d(c) for c in columns], axis=-1).astype(xp.float32)
