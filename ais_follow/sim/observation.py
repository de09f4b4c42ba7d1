"""What a follower senses, and the one definition of the policy's observation vector.

The :class:`ObservationSpec` is stored in every ``policy.json``, so a policy folder says
itself which observations it takes and how they are scaled; the training environment, the
RL controller of validation and the ONNX export all build observations from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.errors import ConfigError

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
    """

    speed_ms: np.ndarray
    power_w: np.ndarray
    gap_m: np.ndarray
    leader_speed_ms: np.ndarray
    depth_below_keel_m: np.ndarray
    cross_section_m2: np.ndarray
    stream_ms: np.ndarray


@dataclass(frozen=True)
class ObservationSpec:
    """The observation vector of a policy: which quantities, in which order, at which scales.

    Parameters
    ----------
    names
        :data:`STUDY_OBSERVATIONS`, optionally followed by :data:`TIME_GAP`.
    v_scale_ms, p_max_w, g_scale_m, h_scale_m, a_scale_m2
        Scales of speed (m/s), power (W), gap (m), depth below keel (m), cross-section (m^2).
    t_scale_s
        Scale of the time gap, s (used only with :data:`TIME_GAP`).
    """

    names: tuple[str, ...]
    v_scale_ms: float
    p_max_w: float
    g_scale_m: float
    h_scale_m: float
    a_scale_m2: float
    t_scale_s: float | None = None

    def __post_init__(self) -> None:
        allowed = (STUDY_OBSERVATIONS, (*STUDY_OBSERVATIONS, TIME_GAP))
        if tuple(self.names) not in allowed:
            raise ConfigError(
                f"observation names must be {list(STUDY_OBSERVATIONS)}, optionally followed by "
                f"{TIME_GAP!r}; got {list(self.names)}"
            )
        scales = [self.v_scale_ms, self.p_max_w, self.g_scale_m, self.h_scale_m, self.a_scale_m2]
        if self.time_gap:
            scales.append(self.t_scale_s)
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

    @classmethod
    def from_env(cls, config: EnvConfig) -> ObservationSpec:
        """The observations of a training environment."""
        with_time_gap = config.time_gap_observation
        return cls(
            names=(*STUDY_OBSERVATIONS, *((TIME_GAP,) if with_time_gap else ())),
            v_scale_ms=config.v_scale_ms,
            p_max_w=config.vessel.p_max_w,
            g_scale_m=config.g_scale_m,
            h_scale_m=config.h_scale_m,
            a_scale_m2=config.a_scale_m2,
            t_scale_s=config.t_scale_s if with_time_gap else None,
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
        return {"names": list(self.names), "scales": scales}

    @classmethod
    def from_json(cls, block: Any, where: str) -> ObservationSpec:
        """Read the ``observation`` block of a ``policy.json`` (errors name ``where``)."""
        try:
            names, scales = tuple(block["names"]), dict(block["scales"])
            return cls(names=names, **scales)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"{where}: 'observation' needs 'names' and 'scales' "
                "(v_scale_ms, p_max_w, g_scale_m, h_scale_m, a_scale_m2[, t_scale_s])"
            ) from exc
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc

    def build(self, state: FollowerState) -> np.ndarray:
        """Normalised observations ``(n, size)``, float32, from physical state.

        In order: speed over ground / v_scale, power / P_max, gap / g_scale, (speed - leader
        speed) / v_scale, depth below keel / h_scale, cross-section / A_scale, stream /
        v_scale; with the time gap, ``gap / v_through_water`` over ``t_scale_s`` clipped to
        [0, 5] (5 where the speed through the water is not positive).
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
        return xp.stack([xp.atleast_1d(c) for c in columns], axis=-1).astype(xp.float32)
