"""The validate job: scenarios x controllers, metrics, time series, figures and a summary.

Writes into a report folder:

- ``metrics.csv`` and ``metrics.parquet``: one row per scenario, controller and follower;
- ``timeseries/<scenario>_<controller>.parquet``: every run, every step, with the followers'
  squat and under-keel clearance (m); of the AR(1) episodes, the first and the worst
  (:func:`traced_ar1_episodes`);
- ``<scenario>.png``: gap, speeds, engine power and river state over time, controllers side by
  side (the platoon with all five followers);
- ``summary.md``: the controllers side by side, with plain statements of where either fails;
- ``validate.toml``: the run's settings (:func:`write_settings`, called by the command).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from ais_follow.atomic import atomic_path, write_text_atomic
from ais_follow.configs import to_dict
from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import RiverProfile
from ais_follow.rl.policy import NumpyActor
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.rollout import rollout
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.config import (
    POLICY_CONTROLLERS,
    SCENARIOS,
    VARIANT_SCENARIOS,
    ValidateConfig,
    VariantConfig,
)
from ais_follow.validation.controllers import (
    Controller,
    GuardTrace,
    IDMController,
    RLController,
    SafetyFilter,
    bounded_idm,
    guard_alone,
    guard_trace,
    idm_params,
    reset_controller,
)
from ais_follow.validation.metrics import (
    follower_metrics,
    min_under_keel_clearance_m,
    scored_reward,
    string_stability,
    under_keel_clearance_m,
)
from ais_follow.validation.scenarios import (
    PLATOON_DROP_S,
    PLATOON_START_KM,
    RHINE_START_KM,
    ChainRun,
    RecordedPair,
    replay_scenario,
    run_cases,
    study_case,
    study_start,
)
from ais_follow.validation.variants import (
    EXCLUSION_COLUMNS,
    VariantSet,
    ZeroPower,
    draw_variants,
)


def chosen_controllers(
    settings: ValidateConfig, config: EnvConfig, actor: NumpyActor | None
) -> list[Controller]:
    """The controllers ``settings.controllers`` names, in the validation world ``config``.

    ``rl`` drives ``actor``; ``idm`` is the IDM in the power domain with the scoring reward's
    mode as its time gap (or ``settings.idm_time_gap_s``); ``idm_bounded`` the IDM under the
    actor's power-rate bound; ``guard`` the actor's guard behind full power asked. With
    ``settings.safety_filter`` each is also run behind the stopping-distance filter of
    ``settings.filter_rule``, as ``<name>+filter``, after all of them.

    Parameters
    ----------
    settings
        The run's settings (:class:`ValidateConfig`).
    config
        The validation world (:func:`ais_follow.validation.scenarios.validation_world`):
        its vessel, its step (s) and its scoring reward.
    actor
        The policy (``None`` where no controller named needs one).

    Raises
    ------
    ConfigError
        If a controller needs the policy and ``actor`` is ``None``, or if the filter's
        ``control_step_s`` is not the world's ``dt_s``: the filter reads the leader's
        braking over its calls, which come once a step.
    """
    needs_actor = sorted(set(POLICY_CONTROLLERS) & set(settings.controllers))
    if needs_actor and actor is None:
        raise ConfigError(f"controllers {needs_actor} need a policy, and none was given")
    law = idm_params(config.reward.mode_s, settings.idm_time_gap_s, settings.idm_desired_speed_ms)
    chosen: list[Controller] = []
    if "rl" in settings.controllers:
        chosen.append(RLController(actor))
    if "idm" in settings.controllers:
        chosen.append(IDMController(config.vessel, law))
    if "idm_bounded" in settings.controllers:
        chosen.append(bounded_idm(config.vessel, actor, law))
    if "guard" in settings.controllers:
        chosen.append(guard_alone(actor))
    if not settings.safety_filter:
        return chosen
    step_s = settings.filter_rule.control_step_s
    if step_s != config.dt_s:
        raise ConfigError(
            f"filter_rule.control_step_s is {step_s} s, but the validation world steps "
            f"every {config.dt_s} s: the filter is called once a step"
        )
    return chosen + [
        SafetyFilter(controller, config.vessel, settings.filter_rule) for controller in chosen
    ]


def run_ar1(config: EnvConfig, controller: Controller, episodes: int, seed: int) -> pd.DataFrame:
    """AR(1) training-like episodes (batched), as a long time-series frame.

    ``episode`` numbers the episodes; ``vessel`` is 1 (the follower). ``asked_power_w`` and
    ``guard_cap_w`` are what the controller asked for in the step and what its guard allowed
    (:func:`trace_columns`).
    """
    frames = []
    reset_controller(controller)

    def act(state: FollowerState) -> np.ndarray:
        return controller(state) / config.vessel.p_max_w

    for record in rollout(config, act, episodes, seed):
        step, info, alive = record.step, record.info, record.alive
        frames.append(
            pd.DataFrame(
                {
                    "time_s": (step + 1) * config.dt_s,
                    "episode": np.arange(episodes),
                    "vessel": 1,
                    "alive": alive,
                    **trace_columns(guard_trace(controller), episodes),  # this step's call
                    **{
                        k: info[k]
                        for k in (
                            "speed_ms",
                            "speed_through_water_ms",
                            "leader_speed_ms",
                            "power_w",
                            "gap_m",
                            "time_gap_s",
                            "depth_below_keel_m",
                            "cross_section_m2",
                            "stream_ms",
                            "reward",
                            "collision",
                            "grounding",
                        )
                    },
                }
            )
        )
    frame = pd.concat(frames, ignore_index=True)
    renamed = {"collision": "collided", "grounding": "grounded"}
    return frame[frame["alive"]].drop(columns="alive").rename(columns=renamed)


def trace_columns(trace: GuardTrace | None, n: int) -> dict[str, np.ndarray]:
    """A controller's last :class:`GuardTrace` as time-series columns of ``n`` followers.

    ``asked_power_w`` (W, the power the controller's law asked for) and ``guard_cap_w`` (W,
    what its guard allowed; ``inf`` without a guard); both NaN for a controller that keeps no
    trace (the IDM).
    """
    if trace is None:
        return {"asked_power_w": np.full(n, np.nan), "guard_cap_w": np.full(n, np.nan)}
    return {
        "asked_power_w": np.broadcast_to(np.asarray(trace.asked_power_w, float), (n,)).copy(),
        "guard_cap_w": np.broadcast_to(np.asarray(trace.guard_cap_w, float), (n,)).copy(),
    }


GUARD_BOUND_TOLERANCE_W = 1.0
"""How far below the power asked for the guard's cap must be for the guard to bind, W."""


def guard_bound_share(asked_power_w: np.ndarray, guard_cap_w: np.ndarray) -> float:
    """Share of a run's steps at which the guard lowered the power asked for.

    A step counts where the guard's cap is below the power asked for by more than
    :data:`GUARD_BOUND_TOLERANCE_W`; NaN for a run without a trace (a controller that keeps
    none).

    Parameters
    ----------
    asked_power_w
        The power asked for at each step, W.
    guard_cap_w
        The guard's cap at each step, W (``inf`` without a guard).
    """
    asked = np.asarray(asked_power_w, float)
    cap = np.asarray(guard_cap_w, float)
    traced = ~np.isnan(asked)
    if not traced.any():
        return math.nan
    return float(np.mean(cap[traced] < asked[traced] - GUARD_BOUND_TOLERANCE_W))


def unavoidable_ar1_episodes(config: EnvConfig, episodes: int, seed: int) -> np.ndarray:
    """Per AR(1) episode, whether its follower grounds or collides even at zero power (bool).

    The AR(1) world's leader, depth, cross-section and stream run in time, whatever the
    follower does, and every episode starts at the study's ``P_0 = 0``, so any controller can
    hold zero power from the first step under any rate bound. Speed over ground is
    monotone in the power, so at zero power the follower is at every step the slowest it
    can be: the least speed through the water (the least squat, while it is not driven
    backwards through the water) and the largest gap. An episode it grounds or collides in
    even so, no controller passes (as the variants' excluded draws,
    :mod:`ais_follow.validation.variants`).

    Parameters
    ----------
    config
        The validation world.
    episodes, seed
        The Monte Carlo's episodes and seed (the same draws as the controllers').
    """
    frame = run_ar1(config, ZeroPower(), episodes, seed)
    failed = (frame["grounded"] | frame["collided"]).groupby(frame["episode"]).any()
    return failed.reindex(range(episodes), fill_value=False).to_numpy(bool)


def traced_ar1_episodes(per_episode: Sequence[Mapping[str, Any]]) -> list[int]:
    """The AR(1) episodes whose every step the report keeps, in order.

    Episode 0 (the one plotted), every episode that collided or grounded, and the episodes
    with the least minimum gap and the least under-keel clearance: the runs a person
    reading the report wants to see step by step.

    Parameters
    ----------
    per_episode
        One metrics row per episode (``episode``, ``collided``, ``grounded``,
        ``min_gap_m`` in m, ``min_under_keel_clearance_m`` in m).
    """
    table = pd.DataFrame(list(per_episode))
    unsafe = table[(table["collided"] > 0) | (table["grounded"] > 0)]["episode"]
    worst = [
        table.loc[table[column].idxmin(), "episode"]
        for column in ("min_gap_m", "min_under_keel_clearance_m")
    ]
    return sorted({0, *(int(e) for e in unsafe), *(int(e) for e in worst)})


def with_under_keel_clearance(frame: pd.DataFrame, config: EnvConfig) -> pd.DataFrame:
    """``frame`` with the followers' ``squat_m`` and ``under_keel_clearance_m`` per step, m.

    The Barrass squat at the speed through the water and the depth below keel less it
    (:func:`ais_follow.validation.metrics.under_keel_clearance_m`, below 0: grounded); NaN
    for the leader (vessel 0), which the metrics do not score.
    """
    depth = frame["depth_below_keel_m"].to_numpy(float)
    clearance = under_keel_clearance_m(
        config.vessel,
        depth,
        frame["speed_through_water_ms"].to_numpy(float),
        frame["cross_section_m2"].to_numpy(float),
    )
    clearance = np.where(frame["vessel"].to_numpy() > 0, clearance, np.nan)
    return frame.assign(squat_m=depth - clearance, under_keel_clearance_m=clearance)


def study_reward(scoring: RewardConfig) -> RewardConfig:
    """The study's reward (its ``beta`` 0.0004, no shaping) with the report's time-gap law.

    Every report scores returns with it beside each policy's own training reward, so
    policies trained with different rewards compare on one scale.
    """
    return RewardConfig().with_law(scoring.mu, scoring.sigma, scoring.t_max_s, scoring.source)


def _metrics_rows(
    scenario: str,
    controller: str,
    frame: pd.DataFrame,
    config: EnvConfig,
    disturbance_s: float | None = PLATOON_DROP_S,
) -> list[dict[str, Any]]:
    mu, sigma, dt = config.reward.mu, config.reward.sigma, config.dt_s
    study = study_reward(config.reward)
    rows = []
    group_keys = ["episode", "vessel"] if "episode" in frame else ["vessel"]
    for key, run in frame[frame["vessel"] > 0].groupby(group_keys):
        # scenario series start at t = 0 with P_0; the AR(1) ones after the first step
        at_start = bool(run["time_s"].iloc[0] == 0.0)
        scored = scored_reward(
            study,
            run["gap_m"].to_numpy(),
            run["speed_through_water_ms"].to_numpy(),
            run["power_w"].to_numpy(),
            dt,
            config.vessel.p_max_w,
            initial_power_w=None if at_start else 0.0,
        )
        m = follower_metrics(
            run["gap_m"].to_numpy(),
            run["time_gap_s"].to_numpy(),
            run["speed_ms"].to_numpy(),
            run["power_w"].to_numpy(),
            run["reward"].to_numpy(),
            run["collided"].to_numpy(),
            run["grounded"].to_numpy(),
            dt,
            mu,
            sigma,
            starts_at_initial_power=at_start,
        )
        follower = int(key[-1]) if isinstance(key, tuple) else int(key)
        row = {"scenario": scenario, "controller": controller, "follower": follower, **asdict(m)}
        row["mean_study_reward"] = float(np.mean(scored))
        row["min_under_keel_clearance_m"] = min_under_keel_clearance_m(
            config.vessel,
            run["depth_below_keel_m"].to_numpy(),
            run["speed_through_water_ms"].to_numpy(),
            run["cross_section_m2"].to_numpy(),
        )
        row["collided"], row["grounded"] = int(m.collided), int(m.grounded)  # counts, as in ar1
        row["guard_bound_share"] = (
            guard_bound_share(run["asked_power_w"].to_numpy(), run["guard_cap_w"].to_numpy())
            if "asked_power_w" in run
            else math.nan
        )
        if "episode" in frame:
            row["episode"] = int(key[0])
        rows.append(row)
    if scenario == "replay":
        for row in rows:
            row.update(_replay_comparison(frame))
    if scenario == "platoon":
        wide = frame.pivot(index="time_s", columns="vessel", values="speed_ms")
        drop = PLATOON_DROP_S if disturbance_s is None else disturbance_s
        result = string_stability(
            [wide[c].to_numpy() for c in sorted(wide.columns)],
            wide.index.to_numpy(),
            transient_s=STRING_TRANSIENT_S,
            window_s=(drop + STRING_WINDOW_S[0], drop + STRING_WINDOW_S[1]),
        )
        for row, std_r, ptp_r in zip(rows, result["std_ratio"], result["ptp_ratio"], strict=True):
            row["string_stability_ratio"] = std_r
            row["string_stability_ptp_ratio"] = ptp_r
            row["string_stable"] = int(result["string_stable"])
    return rows


STRING_TRANSIENT_S = 600.0
"""Platoon: speeds before this time (the initial approach) are left out of the std ratios, s."""
STRING_WINDOW_S = (-100.0, 900.0)
"""Platoon: the peak-to-peak window around the leader's power drop, s from the drop."""


def _replay_comparison(frame: pd.DataFrame) -> dict[str, float]:
    """How far the simulated follower is from the recorded one (RMS differences)."""
    follower = frame[frame["vessel"] == 1]
    speed = follower["speed_ms"] - follower["recorded_speed_ms"]
    gap = follower["gap_m"] - follower["recorded_gap_m"]
    return {
        "rms_speed_vs_recorded_ms": float(np.sqrt(np.mean(speed**2))),
        "rms_gap_vs_recorded_m": float(np.sqrt(np.mean(gap**2))),
        "mean_gap_m": float(follower["gap_m"].mean()),
        "recorded_mean_gap_m": float(follower["recorded_gap_m"].mean()),
    }


def recorded_row(pair: RecordedPair, config: EnvConfig) -> dict[str, Any]:
    """Metrics of the recorded follower itself (``controller`` = ``recorded``).

    Engine power is not in AIS, so the power metrics and the reward are not available.
    """
    unknown = np.full(len(pair.time_s), np.nan)
    m = follower_metrics(
        pair.follower_gap_m,
        pair.follower_time_gap_s,
        pair.follower_speed_ms,
        unknown,
        unknown,
        np.asarray(pair.follower_gap_m, float) <= 0,
        np.zeros(len(pair.time_s), bool),
        1.0,
        config.reward.mu,
        config.reward.sigma,
    )
    row = {"scenario": "replay", "controller": "recorded", "follower": 1, **asdict(m)}
    row["collided"], row["grounded"] = int(m.collided), 0
    row["mean_study_reward"] = math.nan
    row["min_under_keel_clearance_m"] = math.nan  # AIS has no depth below keel
    row.update(
        {
            "rms_speed_vs_recorded_ms": 0.0,
            "rms_gap_vs_recorded_m": 0.0,
            "mean_gap_m": float(np.mean(pair.follower_gap_m)),
            "recorded_mean_gap_m": float(np.mean(pair.follower_gap_m)),
            "replay_event": pair.event_id,
        }
    )
    return row


def draw_variant_sets(
    config: EnvConfig,
    profile: RiverProfile,
    scenarios: Sequence[str],
    n: int,
    seed: int,
    variant_config: VariantConfig | None = None,
) -> dict[str, VariantSet]:
    """The ``n`` variants of each of sine, rhine and platoon in ``scenarios``, by scenario.

    :func:`ais_follow.validation.variants.draw_variants` for each (its leaders are run to
    check the speed floor; they do not depend on any controller).
    """
    return {
        scenario: draw_variants(scenario, n, seed, config, profile, variant_config)
        for scenario in VARIANT_SCENARIOS
        if scenario in scenarios
    }


def run_variants(
    controllers: Sequence[Controller],
    config: EnvConfig,
    profile: RiverProfile,
    scenarios: Sequence[str],
    n: int,
    seed: int,
    variant_config: VariantConfig | None = None,
    drawn: Mapping[str, VariantSet] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run ``n`` drawn variants of sine, rhine and platoon (those in ``scenarios``).

    All variants of a scenario run as one batch per controller
    (:func:`ais_follow.validation.scenarios.run_cases`). ``drawn`` holds variant sets drawn
    before (:func:`draw_variant_sets` with the same arguments), so that a caller running
    many controllers one at a time draws, and checks the leaders, once.

    Returns
    -------
    metrics, cases
        One metrics row per scenario, controller, variant and follower (``variant`` is the
        draw number), and one row per draw with its parameters and ``excluded`` (1 for a
        draw left out: its ``excluded_reason``, the leader below the speed floor or a
        collision even at zero power).
    """
    rows: list[dict[str, Any]] = []
    sets = drawn
    if sets is None:
        sets = draw_variant_sets(config, profile, scenarios, n, seed, variant_config)
    sets = {scenario: sets[scenario] for scenario in VARIANT_SCENARIOS if scenario in scenarios}
    for drawn_set in sets.values():
        for controller in controllers:
            run = run_cases(config, [v.case for v in drawn_set.variants], controller)
            rows += variant_rows(run, drawn_set, controller.name, config)
    return pd.DataFrame(rows), variant_cases(sets)


def variant_rows(
    run: ChainRun, drawn_set: VariantSet, name: str, config: EnvConfig, first: int = 0
) -> list[dict[str, Any]]:
    """Metrics rows (with ``variant``, the draw) of a set's variants from a batched run.

    ``run`` holds the variants in their order from case ``first`` on (the cases before: the
    study's case, :func:`run_with_variants`); ``name`` is the controller's.
    """
    rows = []
    for b, variant in enumerate(drawn_set.variants, first):
        frame = run.frame(b)
        for row in _metrics_rows(
            drawn_set.scenario, name, frame, config, variant.case.disturbance_s
        ):
            rows.append({**row, "variant": variant.draw})
    return rows


def variant_cases(sets: Mapping[str, VariantSet]) -> pd.DataFrame:
    """One row per draw of every set: its parameters and ``excluded`` (1: left out, why)."""
    cases: list[dict[str, Any]] = []
    for scenario, drawn_set in sets.items():
        cases += [
            {"scenario": scenario, "draw": v.draw, "excluded": 0, **v.parameters}
            for v in drawn_set.variants
        ]
        cases += [{**row, "excluded": 1} for row in drawn_set.excluded.to_dict("records")]
    table = pd.DataFrame(cases)
    missing = [column for column in EXCLUSION_COLUMNS if column not in table]
    table = table.reindex(columns=[*table.columns, *missing])  # the same columns, excluded or not
    return table.sort_values(["scenario", "draw"])


def run_with_variants(
    scenario: str,
    config: EnvConfig,
    controller: Controller,
    profile: RiverProfile,
    drawn_set: VariantSet,
) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """The study's case of ``scenario`` and its drawn variants, run as one batch.

    A case's run does not depend on the cases beside it (bit for bit; tested), so this gives
    what the case run alone (:func:`_run_scenario`) and the variants' batch
    (:func:`run_variants`) give, for about the cost of the batch alone.

    Returns
    -------
    frame, rows
        The study case's time series (as ``sine_scenario`` and the others return it) and the
        variants' metrics rows (:func:`variant_rows`).
    """
    case = study_case(scenario, profile, config.vessel.draught_m)
    run = run_cases(config, [case, *(v.case for v in drawn_set.variants)], controller)
    return run.frame(0), variant_rows(run, drawn_set, controller.name, config, first=1)


def variant_summary(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and controller, over the variants (a variant's worst follower counts).

    Columns: ``variants``, ``collided`` and ``grounded`` (variants with any), the minimum and
    median of the variants' minimum gaps (m), the minimum time gap (s), the median settled
    gap (m), the lowest speed over ground (m/s), the least under-keel clearance (m), the
    median and largest RMS and the largest maximum power rate (W/s), the mean study reward
    and, for the platoon, the share of string-stable variants and the largest std and
    peak-to-peak ratios.
    """
    aggregations = {
        "collided": "max",
        "grounded": "max",
        "min_gap_m": "min",
        "min_time_gap_s": "min",
        "settled_gap_m": "min",
        "min_speed_ms": "min",
        "min_under_keel_clearance_m": "min",
        "rms_power_rate_w_s": "max",
        "max_power_rate_w_s": "max",
        "mean_study_reward": "mean",
    }
    platoon = {"string_stable": "max", "string_stability_ratio": "max"}
    platoon["string_stability_ptp_ratio"] = "max"
    present = {k: v for k, v in {**aggregations, **platoon}.items() if k in metrics}
    per_variant = metrics.groupby(["scenario", "controller", "variant"], sort=False).agg(present)
    rows = []
    for (scenario, controller), block in per_variant.groupby(level=[0, 1], sort=False):
        row = {
            "scenario": scenario,
            "controller": controller,
            "variants": len(block),
            "collided": int((block["collided"] > 0).sum()),
            "grounded": int((block["grounded"] > 0).sum()),
            "min_gap_m": float(block["min_gap_m"].min()),
            "median_min_gap_m": float(block["min_gap_m"].median()),
            "min_time_gap_s": float(block["min_time_gap_s"].min()),
            "median_settled_gap_m": float(block["settled_gap_m"].median()),
            "min_speed_ms": float(block["min_speed_ms"].min()),
            "min_under_keel_clearance_m": float(block["min_under_keel_clearance_m"].min()),
            "median_rms_power_rate_w_s": float(block["rms_power_rate_w_s"].median()),
            "max_rms_power_rate_w_s": float(block["rms_power_rate_w_s"].max()),
            "max_power_rate_w_s": float(block["max_power_rate_w_s"].max()),
            "mean_study_reward": float(block["mean_study_reward"].mean()),
        }
        if scenario == "platoon" and "string_stable" in block:
            row["string_stable_share"] = float(block["string_stable"].mean())
            row["max_string_stability_ratio"] = float(block["string_stability_ratio"].max())
            row["max_string_stability_ptp_ratio"] = float(block["string_stability_ptp_ratio"].max())
        rows.append(row)
    return pd.DataFrame(rows)


def validate(
    controllers: Sequence[Controller],
    out: str | Path,
    *,
    config: EnvConfig,
    profile: RiverProfile,
    scenarios: Sequence[str] = SCENARIOS,
    episodes: int = ValidateConfig.episodes,
    seed: int = ValidateConfig.seed,
    replay: RecordedPair | None = None,
    variants: int = ValidateConfig.variants,
    variant_config: VariantConfig | None = None,
) -> pd.DataFrame:
    """Run every scenario with every controller and write the report folder.

    ``replay`` is the recorded pair of the ``replay`` scenario
    (:func:`ais_follow.validation.scenarios.load_recorded_pair`); only that scenario needs it.
    With ``variants`` > 0, that many drawn variants of each of sine, rhine and platoon in
    ``scenarios`` run too (drawn from ``seed``, each scenario's in one batch with its study
    case, :func:`run_with_variants`): ``variants.csv`` /
    ``.parquet`` (per variant), ``variant_cases.csv`` (their parameters, excluded draws
    included), ``variant_summary.csv`` and a section of ``summary.md``. With ``ar1``,
    ``ar1_episodes.csv`` / ``.parquet`` hold the metrics of every Monte-Carlo episode
    (an ``episode`` column) behind its mean row.

    Returns
    -------
    pandas.DataFrame
        The metrics table (also written as CSV and Parquet). For ``ar1`` it holds the mean
        over the Monte-Carlo episodes (collisions and groundings as counts) per controller.
    """
    unknown = sorted(set(scenarios) - set(SCENARIOS))
    if unknown:
        raise ConfigError(f"unknown scenario(s) {unknown}; known: {list(SCENARIOS)}")
    if "replay" in scenarios and replay is None:
        raise ConfigError("the replay scenario needs a recorded pair (an events file)")
    out = Path(out)
    (out / "timeseries").mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    ar1_episodes: list[dict[str, Any]] = []
    series: dict[str, dict[str, pd.DataFrame]] = {}
    unavoidable = unavoidable_ar1_episodes(config, episodes, seed) if "ar1" in scenarios else None
    sets: dict[str, VariantSet] = {}
    if variants > 0:
        sets = draw_variant_sets(config, profile, scenarios, variants, seed, variant_config)
    per_scenario: dict[str, list[dict[str, Any]]] = {scenario: [] for scenario in sets}
    for scenario in scenarios:
        for controller in controllers:
            if scenario in sets:  # the study's case in one batch with its variants
                frame, batch_rows = run_with_variants(
                    scenario, config, controller, profile, sets[scenario]
                )
                per_scenario[scenario] += batch_rows
                rows.extend(_metrics_rows(scenario, controller.name, frame, config))
            elif unavoidable is not None and scenario == "ar1":
                frame = run_ar1(config, controller, episodes, seed)
                per_episode = _ar1_episode_rows(controller.name, frame, config, unavoidable)
                rows.append(_mean_row(per_episode, episodes))
                ar1_episodes.extend(per_episode)
                traced = frame[frame["episode"].isin(traced_ar1_episodes(per_episode))]
                frame = frame[frame["episode"] == 0]
            else:
                frame = _run_scenario(scenario, config, controller, profile, replay)
                rows.extend(_metrics_rows(scenario, controller.name, frame, config))
                if scenario == "replay":
                    rows[-1]["replay_event"] = replay.event_id
            written = with_under_keel_clearance(traced if scenario == "ar1" else frame, config)
            with atomic_path(out / "timeseries" / f"{scenario}_{controller.name}.parquet") as tmp:
                written.to_parquet(tmp, index=False)
            series.setdefault(scenario, {})[controller.name] = frame
        if scenario == "replay":
            rows.append(recorded_row(replay, config))
        plot_scenario(scenario, series[scenario], out / f"{scenario}.png")
    metrics = pd.DataFrame(rows)
    if ar1_episodes:
        _write_table(pd.DataFrame(ar1_episodes), out / "ar1_episodes")
    summary = summary_markdown(metrics, episodes) + river_markdown(profile, scenarios)
    if sets:
        summary += _write_variants(out, sets, per_scenario, seed)
    _write_table(metrics, out / "metrics")
    write_text_atomic(out / "summary.md", summary)
    return metrics


def _write_variants(
    out: Path,
    sets: Mapping[str, VariantSet],
    rows: Mapping[str, list[dict[str, Any]]],
    seed: int,
) -> str:
    """``variants``, ``variant_cases`` and ``variant_summary`` tables; the summary's section.

    ``rows``: each scenario's variant metrics rows, all controllers'. Scenarios in
    :data:`VARIANT_SCENARIOS`' order, whatever order they ran in. Nothing where no variant
    ran (every draw excluded).
    """
    per_variant = pd.DataFrame(
        [row for scenario in VARIANT_SCENARIOS for row in rows.get(scenario, [])]
    )
    if per_variant.empty:
        return ""
    cases = variant_cases({s: sets[s] for s in VARIANT_SCENARIOS if s in sets})
    overview = variant_summary(per_variant)
    _write_table(per_variant, out / "variants")
    _write_table(cases, out / "variant_cases", parquet=False)
    _write_table(overview, out / "variant_summary", parquet=False)
    return variant_markdown(overview, cases, seed)


SETTINGS_FILE = "validate.toml"
"""The run's settings in its report folder (:func:`write_settings`)."""


def write_settings(out: str | Path, settings: ValidateConfig, policy: str | Path | None) -> None:
    """``validate.toml``: the settings of the run, atomically.

    It is a :class:`ValidateConfig` file (``aisfollow validate --config`` repeats the run with
    it); the policy folder is named in a comment at its top.

    Parameters
    ----------
    out
        The report folder.
    settings
        The settings the run used.
    policy
        The policy folder validated (``None``: none, the IDM alone).
    """
    header = f"# aisfollow validate settings; policy: {policy if policy is not None else 'none'}\n"
    write_text_atomic(Path(out) / SETTINGS_FILE, header + tomli_w.dumps(to_dict(settings)))


def _write_table(table: pd.DataFrame, stem: Path, parquet: bool = True) -> None:
    """``stem``.csv (and .parquet), each written atomically."""
    with atomic_path(stem.with_suffix(".csv")) as tmp:
        table.to_csv(tmp, index=False)
    if parquet:
        with atomic_path(stem.with_suffix(".parquet")) as tmp:
            table.to_parquet(tmp, index=False)


def variant_markdown(overview: pd.DataFrame, cases: pd.DataFrame, seed: int) -> str:
    """The variants' section of ``summary.md``: one table, then the failures in words."""
    drawn = cases.groupby("scenario")["excluded"].agg(["size", "sum"])
    lines = [
        "## variants",
        "",
        f"Drawn variants (seed {seed}; parameters in `variant_cases.csv`), a variant's worst "
        "follower counted: collisions and groundings are numbers of variants.",
        "",
    ]
    reasons = cases.get("excluded_reason", pd.Series(index=cases.index, dtype=object))
    for scenario, (size, excluded) in drawn.iterrows():
        why = reasons[(cases["scenario"] == scenario) & (cases["excluded"] == 1)]
        counts = ", ".join(f"{count} {reason}" for reason, count in why.value_counts().items())
        lines.append(
            f"- {scenario}: {size - excluded} variants, {excluded} draws excluded"
            + (f" ({counts})" if counts else "")
        )
    lines.append("")
    lines += _table_lines(overview, [c for c in overview.columns if overview[c].notna().any()])
    lines.append("")
    for _, row in overview.iterrows():
        if row["collided"] or row["grounded"]:
            lines.append(
                f"- **{row['controller']}, {row['scenario']}: collides in {row['collided']} "
                f"and grounds in {row['grounded']} of {row['variants']} variants.**"
            )
    return "\n".join(lines) + "\n"


def _run_scenario(
    scenario: str,
    config: EnvConfig,
    controller: Controller,
    profile: RiverProfile,
    replay: RecordedPair | None,
) -> pd.DataFrame:
    if scenario == "replay":
        assert replay is not None
        return replay_scenario(config, controller, profile, replay)
    case = study_case(scenario, profile, config.vessel.draught_m)
    return run_cases(config, case, controller).frame(0)


def _ar1_episode_rows(
    name: str, frame: pd.DataFrame, config: EnvConfig, unavoidable: np.ndarray
) -> list[dict[str, Any]]:
    """One metrics row per AR(1) episode, each with ``unavoidable`` (1: no controller passes)."""
    rows = _metrics_rows("ar1", name, frame, config)
    for row in rows:
        row["unavoidable"] = int(unavoidable[row["episode"]])
    return rows


def _mean_row(rows: list[dict[str, Any]], episodes: int) -> dict[str, Any]:
    frame = pd.DataFrame(rows)
    numeric = frame.select_dtypes("number").drop(columns=["follower", "episode"], errors="ignore")
    out = {"scenario": rows[0]["scenario"], "controller": rows[0]["controller"], "follower": 1}
    out.update({k: float(v) for k, v in numeric.mean().items()})
    out["collided"] = int(frame["collided"].sum())
    out["grounded"] = int(frame["grounded"].sum())
    out["min_gap_m"] = float(frame["min_gap_m"].min())
    out["min_time_gap_s"] = float(frame["min_time_gap_s"].min())
    out["min_speed_ms"] = float(frame["min_speed_ms"].min())
    out["min_under_keel_clearance_m"] = float(frame["min_under_keel_clearance_m"].min())
    if "unavoidable" in frame:  # AR(1): episodes no controller passes, and the others' failures
        avoidable = frame["unavoidable"] == 0
        out["unavoidable"] = int((~avoidable).sum())
        out["collided_avoidable"] = int(frame.loc[avoidable, "collided"].sum())
        out["grounded_avoidable"] = int(frame.loc[avoidable, "grounded"].sum())
    out["episodes"] = episodes
    return out


def plot_scenario(scenario: str, runs: dict[str, pd.DataFrame], path: Path) -> None:
    """Gap, speeds, engine power and river state over time for each controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        4, len(runs), figsize=(6 * len(runs), 10), sharex=True, squeeze=False, dpi=100
    )
    for col, (name, frame) in enumerate(runs.items()):
        ax_gap, ax_speed, ax_power, ax_river = axes[:, col]
        for vessel, run in frame.groupby("vessel"):
            label = "leader" if vessel == 0 else f"follower {vessel}"
            t = run["time_s"].to_numpy()
            if vessel > 0:
                ax_gap.plot(t, run["gap_m"], label=label)
                ax_power.plot(t, run["power_w"] / 1e6, label=label)
            if vessel > 0 and "recorded_gap_m" in run:
                ax_gap.plot(t, run["recorded_gap_m"], "C3:", label="recorded follower")
                ax_speed.plot(t, run["recorded_speed_ms"], "C3:", lw=1.0, label="recorded")
            ax_speed.plot(t, run["speed_ms"], label=label, lw=1.0)
        if "leader_speed_ms" in frame:
            ax_speed.plot(frame["time_s"], frame["leader_speed_ms"], "k--", lw=1.0, label="leader")
        first = frame[frame["vessel"] == frame["vessel"].max()]
        ax_river.plot(first["time_s"], first["depth_below_keel_m"], label="depth below keel (m)")
        ax_river.plot(first["time_s"], first["stream_ms"], label="stream (m/s)")
        ax_river2 = ax_river.twinx()
        ax_river2.plot(
            first["time_s"], first["cross_section_m2"], "C2:", label="cross-section (m^2)"
        )
        ax_river2.set_ylabel("cross-section (m^2)")
        ax_gap.set_title(f"{scenario}: {name}")
        ax_gap.set_ylabel("gap (m)")
        ax_speed.set_ylabel("speed over ground (m/s)")
        ax_power.set_ylabel("engine power (MW)")
        ax_river.set_ylabel("river (last follower)")
        ax_river.set_xlabel("time (s)")
        for ax in (ax_gap, ax_speed, ax_river):
            ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


SCENARIO_COLUMNS = {
    "platoon": ("string_stability_ratio", "string_stability_ptp_ratio"),
    "replay": (
        "mean_gap_m",
        "recorded_mean_gap_m",
        "rms_gap_vs_recorded_m",
        "rms_speed_vs_recorded_ms",
    ),
}
"""Extra columns shown in ``summary.md`` for some scenarios."""


def river_markdown(profile: RiverProfile, scenarios: Sequence[str]) -> str:
    """The river section of ``summary.md``: which profile the profile scenarios ran on.

    Parameters
    ----------
    profile
        The river profile of ``rhine``, ``platoon`` and ``replay``.
    scenarios
        The scenarios run; without any of those three the section is empty.

    Returns
    -------
    str
        Markdown lines: the profile's source, km range and direction, and where the study's
        cases start on it.
    """
    on_profile = [s for s in ("rhine", "platoon", "replay") if s in scenarios]
    if not on_profile:
        return ""
    first, last = float(profile.km[0]), float(profile.km[-1])
    way = "grow" if profile.km_increases_downstream else "fall"
    lines = [
        "## River",
        "",
        f"{', '.join(on_profile)} ran on the profile `{profile.source}`: km {first:g} to "
        f"{last:g}, the km {way} downstream.",
    ]
    for scenario, study_km in (("rhine", RHINE_START_KM), ("platoon", PLATOON_START_KM)):
        if scenario in scenarios:
            start = study_start(profile, study_km)
            note = "" if start == study_km else f" (the study's km {study_km:g} is not on it)"
            lines.append(f"- {scenario}: from km {start:g}, downstream{note}.")
    return "\n".join([*lines, "", ""])


def summary_markdown(metrics: pd.DataFrame, episodes: int) -> str:
    """Controllers side by side per scenario, and where either fails."""
    lines = ["# Validation summary", ""]
    columns = [
        "controller",
        "follower",
        "collided",
        "grounded",
        "min_under_keel_clearance_m",
        "min_gap_m",
        "min_time_gap_s",
        "mean_time_gap_s",
        "share_time_gap_in_central_80",
        "rms_power_rate_w_s",
        "max_decel_ms2",
        "settled_gap_m",
        "mean_reward",
        "mean_study_reward",
        "guard_bound_share",
    ]
    for scenario, block in metrics.groupby("scenario", sort=False):
        lines += [f"## {scenario}", ""]
        if scenario == "ar1":
            lines += [
                f"Monte-Carlo over {episodes} AR(1) episodes: collisions and groundings are "
                "counts, the rest means (minimum gap, time gap and under-keel clearance: minima).",
                "",
            ]
        if scenario == "replay":
            event = block["replay_event"].dropna()
            lines += [
                f"Event {_fmt(int(event.iloc[0])) if len(event) else '?'} of the events file: "
                "the recorded leader is replayed; `recorded` is the recorded follower (AIS "
                "has no engine power, so its power metrics and reward are n/a).",
                "",
            ]
        shown = [
            c
            for c in [*columns, *SCENARIO_COLUMNS.get(str(scenario), ())]
            if c in block and block[c].notna().any()
        ]
        lines += _table_lines(block, shown)
        lines.append("")
        for _, row in block.iterrows():
            problems = []
            if row["collided"]:
                problems.append(f"collided ({_fmt(row['collided'])})")
            if row["grounded"]:
                problems.append(f"grounded ({_fmt(row['grounded'])})")
            unavoidable = _unavoidable_note(row)
            if problems and unavoidable:
                problems.append(unavoidable)
            if problems:
                lines.append(
                    f"- **{row['controller']}, follower {row['follower']}: {', '.join(problems)}.**"
                )
        lines += _string_lines(block)
        lines.append("")
    return "\n".join(lines) + "\n"


def _unavoidable_note(row: pd.Series) -> str:
    """For an AR(1) row with unavoidable episodes, how many and the failures in the others."""
    count = row.get("unavoidable")
    if count is None or pd.isna(count) or count <= 0:
        return ""
    return (
        f"{_fmt(int(count))} episodes unavoidable (grounded or collided even at zero power; in"
        f" the others collided {_fmt(int(row['collided_avoidable']))}, grounded"
        f" {_fmt(int(row['grounded_avoidable']))})"
    )


def _string_lines(block: pd.DataFrame) -> list[str]:
    """One line per controller on string stability (platoon only)."""
    if "string_stable" not in block or block["string_stable"].isna().all():
        return []
    lines = []
    for name, string in block.groupby("controller", sort=False):
        if (string["string_stable"] == 0).any():
            lines.append(f"- **{name}: not string stable ({_largest_ratios(string)}).**")
        else:
            lines.append(f"- {name}: string stable (every ratio at or below 1).")
    return lines


def _largest_ratios(string: pd.DataFrame) -> str:
    """Each amplification ratio's largest value and its follower, as ``summary.md`` says it.

    E.g. ``largest std ratio 0.919 at follower 1, largest peak-to-peak ratio 1.031 at
    follower 2``, then what string stable means.
    """
    parts = []
    for column, label in (
        ("string_stability_ratio", "largest std ratio"),
        ("string_stability_ptp_ratio", "largest peak-to-peak ratio"),
    ):
        worst = string.loc[string[column].idxmax()]
        parts.append(f"{label} {worst[column]:.3f} at follower {int(worst['follower'])}")
    return ", ".join(parts) + "; string stable: every ratio at or below 1"


def _table_lines(table: pd.DataFrame, columns: list[str]) -> list[str]:
    """A markdown table of ``columns``, one line per row."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c]) for c in columns) + " |")
    return lines


def _fmt(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:,.0f}"
    return str(value)
