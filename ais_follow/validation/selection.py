"""Choosing among trained policies on a selection suite of its own, apart from the report.

A policy is chosen on the fixed validation world at a *selection seed*, never the seed its
report uses (:data:`ais_follow.validation.config.ValidateConfig.seed`), so that the figures
reported afterwards are on episodes and variants the choice never saw. The suite: AR(1)
episodes, the study's sine, Rhine and platoon cases, drawn variants of each of the three, and
replays of recorded leaders up- and downstream. A policy that does not follow (AR(1) study
reward below a share of the IDM's on the same episodes, or a follower drifting backwards with
the stream in a case, variant or replay) ranks last: near-zero power never collides. The
ranking is then the issue's, after the unsafe runs: fewest collisions and groundings, then
the worst-case minimum gap (banded at a floor, so that policies that all keep the floor are
told apart by what follows), then comfort (within the RMS power-rate limit), then the AR(1)
study reward. Where the suite holds at least one set of the Done-when's AR(1) batches, each
policy's chance that a fresh set passes the AR(1) targets is estimated from its episodes
(:mod:`ais_follow.validation.pass_chance`), and ``rank_by = "pass_chance"`` ranks by it.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ais_follow.atomic import output_set
from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import RiverProfile
from ais_follow.rl.policy import load_policy
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.config import VARIANT_SCENARIOS, ChanceConfig, SelectionConfig
from ais_follow.validation.controllers import Controller, IDMController, IDMParams, RLController
from ais_follow.validation.job import (
    _metrics_rows,
    _run_scenario,
    draw_variant_sets,
    run_ar1,
    run_with_variants,
)
from ais_follow.validation.pass_chance import ALL_TARGETS, chance_table, episode_failures
from ais_follow.validation.scenarios import RecordedPair, validation_world
from ais_follow.validation.targets import TargetConfig
from ais_follow.validation.variants import VariantSet


def policy_controller(folder: str | Path) -> Controller:
    """The RL controller of a policy folder (named after the folder)."""
    return RLController(load_policy(folder), name=str(folder))


CHANCE_TARGETS = ("ar1_safe", "ar1_min_gap", "ar1_rms_power_rate", "ar1_reward", ALL_TARGETS)
"""The AR(1) targets whose pass chance ``select`` reports, as ``chance_<target>`` columns."""

IDM_REFERENCE = "IDM (reference)"
"""The ``policy`` name of the IDM's row where ``select`` screens it beside the policies."""


def idm_controller() -> Controller:
    """The IDM baseline as validate runs it (time gap at the study law's mode)."""
    world = validation_world(RewardConfig())
    return IDMController(world.vessel, IDMParams(time_gap_s=world.reward.mode_s))


def suite_metrics(
    controller: Controller,
    profile: RiverProfile,
    config: SelectionConfig,
    drawn: Mapping[str, VariantSet] | None = None,
    replays: Sequence[RecordedPair] = (),
) -> pd.DataFrame:
    """Metrics rows of one controller over the selection suite (one row per run and follower).

    ``scenario`` is ``ar1``, ``sine``, ``rhine``, ``platoon``, ``replay`` (with
    ``replay_event``) or ``<name>_variants`` (with ``variant``); AR(1) rows are per episode.
    Scored with the study's reward. ``drawn``: the suite's variants drawn before
    (:func:`suite_variants`), else they are drawn here; ``replays``: the recorded pairs
    (:func:`ais_follow.validation.scenarios.load_recorded_pairs`).
    """
    world: EnvConfig = validation_world(RewardConfig())
    frame = run_ar1(world, controller, config.episodes, config.seed)
    rows = _metrics_rows("ar1", controller.name, frame, world)
    if drawn is None:
        drawn = suite_variants(profile, config)
    variant_rows: list[dict[str, Any]] = []
    for scenario in VARIANT_SCENARIOS:
        if scenario in drawn:  # the study's case in one batch with its variants
            frame, batch_rows = run_with_variants(
                scenario, world, controller, profile, drawn[scenario]
            )
            variant_rows += [{**row, "scenario": f"{scenario}_variants"} for row in batch_rows]
        else:
            frame = _run_scenario(scenario, world, controller, profile, None)
        rows += _metrics_rows(scenario, controller.name, frame, world)
    for pair in replays:
        frame = _run_scenario("replay", world, controller, profile, pair)
        replayed = _metrics_rows("replay", controller.name, frame, world)
        rows += [{**row, "replay_event": pair.event_id} for row in replayed]
    return pd.DataFrame(rows + variant_rows)


def summarise_suite(metrics: pd.DataFrame) -> dict[str, Any]:
    """One policy's selection figures from its :func:`suite_metrics`.

    Returns
    -------
    dict
        ``unsafe_runs`` (runs that collided or grounded: AR(1) episodes, cases, variants
        and replays; ``unsafe_ar1_runs`` of them AR(1) episodes), ``worst_min_gap_m``
        (smallest minimum gap anywhere, m), the smallest per scenario
        (``min_gap_<scenario>_m``), ``min_speed_ms`` (the lowest speed over ground
        of any follower anywhere, m/s) and ``min_speed_outside_ar1_ms`` (outside the AR(1)
        episodes, m/s; NaN where the suite has no other run), ``max_rms_power_rate_w_s``,
        the AR(1) ``ar1_mean_study_reward`` (per step, the study's reward, as validate
        reports it),
        the sine and Rhine cases' ``sine_settled_gap_m`` and ``rhine_settled_gap_m``, the
        largest ratio of a replay's mean gap to the recorded follower's
        (``max_replay_gap_ratio``) and the platoon's largest ratios over the case and its
        variants.
    """
    unsafe = (metrics["collided"] > 0) | (metrics["grounded"] > 0)
    ar1 = metrics[metrics["scenario"] == "ar1"]
    platoon = metrics[metrics["scenario"].isin(["platoon", "platoon_variants"])]
    sine = metrics[metrics["scenario"] == "sine"]
    rhine = metrics[metrics["scenario"] == "rhine"]
    replay = metrics[metrics["scenario"] == "replay"]
    # one run = one AR(1) episode, one case, or one variant (its worst follower)
    keys = [c for c in ("scenario", "episode", "variant", "replay_event") if c in metrics]
    per_run = unsafe.groupby([metrics[c] for c in keys], dropna=False).any()
    summary: dict[str, Any] = {
        "unsafe_runs": int(per_run.sum()),
        "unsafe_ar1_runs": int((unsafe & (metrics["scenario"] == "ar1")).sum()),
        "runs": len(per_run),
        "worst_min_gap_m": float(metrics["min_gap_m"].min()),
        "min_speed_ms": float(metrics["min_speed_ms"].min()),
        "min_speed_outside_ar1_ms": float(
            metrics.loc[metrics["scenario"] != "ar1", "min_speed_ms"].min()
        ),
        "max_rms_power_rate_w_s": float(metrics["rms_power_rate_w_s"].max()),
        "ar1_mean_study_reward": float(ar1["mean_study_reward"].mean()),
        "sine_settled_gap_m": float(sine["settled_gap_m"].iloc[0]) if len(sine) else math.nan,
        "rhine_settled_gap_m": float(rhine["settled_gap_m"].iloc[0]) if len(rhine) else math.nan,
        "max_replay_gap_ratio": float((replay["mean_gap_m"] / replay["recorded_mean_gap_m"]).max())
        if len(replay)
        else math.nan,
        "max_string_stability_ratio": float(platoon["string_stability_ratio"].max()),
        "max_string_stability_ptp_ratio": float(platoon["string_stability_ptp_ratio"].max()),
    }
    for scenario, block in metrics.groupby("scenario"):
        summary[f"min_gap_{scenario}_m"] = float(block["min_gap_m"].min())
    return summary


def rank(
    summaries: pd.DataFrame, config: SelectionConfig, idm_reward: float | None = None
) -> pd.DataFrame:
    """Policies best first: following, unsafe runs, worst minimum gap (banded), comfort, reward.

    With ``config.rank_by == "pass_chance"``, the unsafe runs outside the AR(1) episodes
    and then the chance of passing the AR(1) targets together (``chance_ar1_all``) take the
    place of the unsafe runs.

    A policy *follows* where its AR(1) study reward is at least ``min_reward_share`` of
    ``idm_reward`` (no reward condition without it), none of its followers falls below
    ``min_speed_over_ground_ms`` outside the AR(1) episodes (``min_speed_outside_ar1_ms``),
    and its sine and Rhine cases settle no farther
    behind than ``max_settled_gap_m`` (where the summaries hold them); the others rank
    last: a policy that hangs back or drifts at near-zero power is never unsafe, and the gap
    alone would choose it. Then the fewest unsafe runs (collisions and groundings: a
    grounding leaves the gap intact), the worst minimum gap capped at ``gap_floor_m`` (all
    policies above the floor tie), an RMS power rate within the limit, and the AR(1) study
    reward.

    Parameters
    ----------
    summaries
        One row per policy (:func:`summarise_suite`), with a ``policy`` column, and
        ``chance_ar1_all`` (:func:`suite_pass_chance`) to rank by the pass chance.
    config
        The floor, the comfort limit, the reward share and the rule.
    idm_reward
        The IDM's AR(1) study reward per step on the same episodes.

    Returns
    -------
    pandas.DataFrame
        ``summaries`` ranked, with a ``follows`` column.
    """
    reward = summaries["ar1_mean_study_reward"]
    follows = (
        np.ones(len(summaries), bool)
        if idm_reward is None
        else (reward >= config.min_reward_share * idm_reward).to_numpy()
    )
    if "min_speed_outside_ar1_ms" in summaries:  # no such run (NaN) does not count against it
        slowest = summaries["min_speed_outside_ar1_ms"]
        follows = follows & ~(slowest < config.min_speed_over_ground_ms).to_numpy()
    for column in ("sine_settled_gap_m", "rhine_settled_gap_m"):
        if column in summaries:  # a case not run (NaN) does not count against a policy
            follows = follows & ~(summaries[column] > config.max_settled_gap_m).to_numpy()
    ranked = summaries.assign(
        follows=follows,
        _gap=np.minimum(summaries["worst_min_gap_m"], config.gap_floor_m),
        _comfort=summaries["max_rms_power_rate_w_s"] <= config.max_rms_power_rate_w_s,
    )
    safety: list[str] = ["unsafe_runs"]
    if config.rank_by == "pass_chance":
        if "chance_ar1_all" not in summaries or summaries["chance_ar1_all"].isna().any():
            raise ConfigError(
                "ranking by the pass chance needs every policy's chance_ar1_all: a suite of at "
                "least one set of AR(1) batches, with the IDM's episodes beside them"
            )
        ranked["_unsafe_cases"] = summaries["unsafe_runs"] - summaries["unsafe_ar1_runs"]
        safety = ["_unsafe_cases", "chance_ar1_all"]
    keys = ["follows", *safety, "_gap", "_comfort", "ar1_mean_study_reward"]
    ascending = [key in ("unsafe_runs", "_unsafe_cases") for key in keys]
    ranked = ranked.sort_values(keys, ascending=ascending, kind="stable")
    return ranked.drop(columns=["_gap", "_comfort", "_unsafe_cases"], errors="ignore").reset_index(
        drop=True
    )


def suite_variants(profile: RiverProfile, config: SelectionConfig) -> dict[str, VariantSet]:
    """The suite's drawn variants of sine, rhine and platoon (none without variants).

    They do not depend on the policy, so :func:`select_policies` draws them once for all.
    """
    if config.variants < 1:
        return {}
    world = validation_world(RewardConfig())
    return draw_variant_sets(world, profile, VARIANT_SCENARIOS, config.variants, config.seed)


def idm_ar1_rows(config: SelectionConfig) -> pd.DataFrame:
    """The IDM's metrics rows of the suite's AR(1) episodes (one per episode)."""
    world = validation_world(RewardConfig())
    controller = idm_controller()
    frame = run_ar1(world, controller, config.episodes, config.seed)
    return pd.DataFrame(_metrics_rows("ar1", controller.name, frame, world)).assign(scenario="ar1")


def idm_ar1_reward(config: SelectionConfig) -> float:
    """The IDM's AR(1) study reward per step on the suite's episodes."""
    return float(idm_ar1_rows(config)["mean_study_reward"].mean())


def suite_pass_chance(
    metrics: pd.DataFrame,
    baseline: pd.DataFrame,
    targets: TargetConfig,
    chance: ChanceConfig,
) -> dict[str, float]:
    """The chance that a fresh set of AR(1) batches passes each target, from the suite.

    The suite's AR(1) episodes are a screening batch of the fixed world's AR(1) scenario,
    as ``aisfollow pass-chance`` reads one from a validate report
    (:func:`ais_follow.validation.pass_chance.chance_table`): the chance is that of a set of
    ``targets.ar1_batches`` x ``targets.ar1_batch_episodes`` distinct episodes drawn from
    them. The reward target compares with ``baseline`` on the same episodes (for the IDM
    against itself, every batch ties and passes).

    Parameters
    ----------
    metrics
        One controller's suite metrics (:func:`suite_metrics`); its ``ar1`` rows are read.
    baseline
        The IDM's metrics rows of the same AR(1) episodes.
    targets
        The Done-when's thresholds and batch sizes.
    chance
        Draws, resamples, level and seed.

    Returns
    -------
    dict
        ``chance_<target>`` for each of :data:`CHANCE_TARGETS`, and the interval of the
        targets together (``chance_ar1_all_low``, ``chance_ar1_all_high``); empty where the
        suite holds fewer AR(1) episodes than one set.

    Raises
    ------
    ConfigError
        Where the baseline's AR(1) episodes are not the controller's.
    """
    own = metrics[metrics["scenario"] == "ar1"].sort_values("episode")
    base = baseline[baseline["scenario"] == "ar1"].sort_values("episode")
    if own["episode"].to_list() != base["episode"].to_list():
        raise ConfigError("the IDM's AR(1) episodes are not the policy's; the chance needs both")
    if len(own) < targets.ar1_batches * targets.ar1_batch_episodes:
        return {}
    table = chance_table(
        episode_failures(own, targets),
        episode_failures(base, targets),
        targets,
        chance,
        baseline_rows=False,  # the IDM's own chances are its own row's
    )
    rows = table[table["controller"] == targets.controller].set_index("target")
    chances = {f"chance_{target}": float(rows.loc[target, "chance"]) for target in CHANCE_TARGETS}
    chances["chance_ar1_all_low"] = float(rows.loc[ALL_TARGETS, "low"])
    chances["chance_ar1_all_high"] = float(rows.loc[ALL_TARGETS, "high"])
    return chances


def select_policies(
    folders: list[str | Path],
    out: str | Path,
    profile: RiverProfile,
    config: SelectionConfig | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    replays: Sequence[RecordedPair] = (),
    with_idm: bool = False,
    targets: TargetConfig | None = None,
    chance: ChanceConfig | None = None,
) -> pd.DataFrame:
    """Run the selection suite on every policy folder and rank them.

    Writes ``selection.csv`` (one ranked row per policy, :func:`summarise_suite`'s figures,
    ``follows`` against the IDM's AR(1) reward on the same episodes, ``reference``, and
    where the suite holds at least one set of AR(1) batches, :func:`suite_pass_chance`'s
    ``chance_*`` columns) and ``suite_metrics.parquet`` (every run's metrics) to ``out``,
    atomically.

    Parameters
    ----------
    folders
        Policy folders (``policy.json`` + ``policy.safetensors``).
    out
        Report folder.
    profile
        River profile of the Rhine and platoon cases.
    config
        The suite and the ranking (default :class:`SelectionConfig`).
    workers
        Processes screening policies side by side (one per core).
    progress
        Called with (done, total) after each policy.
    replays
        Recorded pairs to replay (:func:`ais_follow.validation.scenarios.load_recorded_pairs`
        with ``config.replays_per_direction``).
    with_idm
        Also screen the IDM baseline on the same suite, as a row named
        :data:`IDM_REFERENCE` ranked among the policies (``reference`` true): which of its
        runs are unsafe, where it drifts, and how comfortable it is, beside theirs.
    targets
        The AR(1) targets and the set size of the pass chance (default
        :class:`~ais_follow.validation.targets.TargetConfig`: 3 batches of 500).
    chance
        Draws, resamples, level and seed of the pass chance (default :class:`ChanceConfig`).
    """
    config = config or SelectionConfig()
    targets = targets or TargetConfig()
    chance = chance or ChanceConfig()
    names = [str(f) for f in folders]
    if not names:
        raise ConfigError("select needs at least one policy folder")
    set_size = targets.ar1_batches * targets.ar1_batch_episodes
    if config.rank_by == "pass_chance" and config.episodes < set_size:
        raise ConfigError(
            f"ranking by the pass chance needs at least {set_size} AR(1) episodes in the suite "
            f"({targets.ar1_batches} batches of {targets.ar1_batch_episodes}), got "
            f"{config.episodes}; the chance is only as good as the episodes, 20000 are usual"
        )
    for name in names:
        if not (Path(name) / "policy.json").exists():
            raise ConfigError(f"{name}: no policy.json (not a policy folder)")
    if with_idm:
        names.append(IDM_REFERENCE)
    frames: list[pd.DataFrame] = []
    with contextlib.ExitStack() as stack:
        mapped: Callable[..., Any] = map  # in this process, or spread over spawned ones
        if workers > 1:
            context = multiprocessing.get_context("spawn")
            mapped = stack.enter_context(ProcessPoolExecutor(workers, mp_context=context)).map
        drawn = suite_variants(profile, config)
        screened = mapped(
            suite_metrics_of,
            names,
            repeat(profile),
            repeat(config),
            repeat(drawn),
            repeat(tuple(replays)),
        )
        for done, frame in enumerate(screened, 1):  # in the folders' order
            frames.append(frame)
            if progress:
                progress(done, len(names))
    summaries = pd.DataFrame(
        [{"policy": f["policy"].iloc[0], **summarise_suite(f)} for f in frames]
    )
    summaries["reference"] = summaries["policy"] == IDM_REFERENCE
    # the IDM's frame holds its AR(1) episodes: no second run of them
    idm_rows = frames[-1] if with_idm else idm_ar1_rows(config)
    idm_reward = float(idm_rows.loc[idm_rows["scenario"] == "ar1", "mean_study_reward"].mean())
    if config.episodes >= set_size:
        chances = [suite_pass_chance(f, idm_rows, targets, chance) for f in frames]
        summaries = pd.concat([summaries, pd.DataFrame(chances)], axis=1)
    ranked = rank(summaries, config, idm_reward)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with output_set() as outputs:  # both tables new, or both as they were
        ranked.to_csv(outputs.stage(out / "selection.csv"), index=False)
        pd.concat(frames, ignore_index=True).to_parquet(
            outputs.stage(out / "suite_metrics.parquet"), index=False
        )
    return ranked


def suite_metrics_of(
    folder: str,
    profile: RiverProfile,
    config: SelectionConfig,
    drawn: Mapping[str, VariantSet] | None = None,
    replays: Sequence[RecordedPair] = (),
) -> pd.DataFrame:
    """:func:`suite_metrics` of a policy folder, or of the IDM (:data:`IDM_REFERENCE`)."""
    controller = idm_controller() if folder == IDM_REFERENCE else policy_controller(folder)
    return suite_metrics(controller, profile, config, drawn, replays).assign(policy=folder)
