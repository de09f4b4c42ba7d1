"""Issue 17's Done-when targets, checked on validate reports.

Each target is checked on the tables that ``aisfollow validate`` writes: ``metrics.csv``
(the default cases and the AR(1) mean rows), ``ar1_episodes.csv`` (every AR(1) episode) and
``variants.csv`` (every drawn variant). A target is ``pass`` when the reports hold enough to
measure it (the cases it names, ``--variants 50`` of each varied scenario, three AR(1)
batches of 500 episodes at distinct seeds) and nothing in them misses it; ``fail`` when
something misses it, however much was measured; else ``not measured``. Every row says what
was measured, so a ``not measured`` still shows how far the reports go.

The functions here are pure: they take the tables (:class:`ValidationReport`) and return a
table; :func:`ais_follow.validation.targets_job.targets_report` reads the report folders
and writes ``targets.csv`` and ``targets.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import pandas as pd

from ais_follow.errors import ConfigError

PASS, FAIL, NOT_MEASURED = "pass", "fail", "not measured"
"""A target's status."""

CASES = ("sine", "rhine", "platoon", "replay")
"""The default cases the targets name; with the AR(1) batches, the study's five scenarios."""

VARIED = ("sine", "rhine", "platoon")
"""The scenarios whose drawn variants the targets count."""

COLUMNS = ("target", "requirement", "status", "value", "measured", "reports")
"""The columns of the targets table (:func:`check_targets`)."""

AVOIDABLE_REQUIREMENT = (
    "(proposed in issue 17's notes, not the Done-when) no collision or grounding in the AR(1) "
    "episodes that zero power passes"
)


@dataclass(frozen=True)
class TargetConfig:
    """The thresholds of issue 17's Done-when, and what they are checked on.

    Parameters
    ----------
    controller
        The controller the targets are for (validate's ``rl``: the policy, without the
        safety filter).
    baseline
        The controller whose AR(1) study reward the policy's must reach (validate's ``idm``).
    min_variants
        Drawn variants of each of sine, rhine and platoon that must be measured.
    ar1_batches
        AR(1) batches, at distinct seeds, that must be measured.
    ar1_batch_episodes
        Episodes a batch must have to count.
    ar1_min_gap_m
        Least gap in every AR(1) episode, m.
    ar1_study_min_gap_m
        The study's least AR(1) gap, m; episodes below it are counted beside the target.
    sine_settled_gap_m
        Range of the default sine case's settled gap, m.
    rhine_min_gap_m
        Least gap in the default Rhine case, m.
    max_string_stability_ratio
        Largest ratio of a platoon follower's gap spread to its predecessor's (standard
        deviation), every follower of the default platoon.
    max_string_stability_ptp_ratio
        The same for the peak-to-peak spread.
    max_rms_power_rate_w_s
        Largest RMS rate of change of the engine power in any run (default cases, AR(1)
        episodes and variants), W/s.
    """

    controller: str = "rl"
    baseline: str = "idm"
    min_variants: int = 50
    ar1_batches: int = 3
    ar1_batch_episodes: int = 500
    ar1_min_gap_m: float = 100.0
    ar1_study_min_gap_m: float = 150.0
    sine_settled_gap_m: tuple[float, float] = (100.0, 250.0)
    rhine_min_gap_m: float = 200.0
    max_string_stability_ratio: float = 1.0
    max_string_stability_ptp_ratio: float = 1.05
    max_rms_power_rate_w_s: float = 10_000.0

    def __post_init__(self) -> None:
        for name in ("min_variants", "ar1_batches", "ar1_batch_episodes"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in (
            "ar1_min_gap_m",
            "ar1_study_min_gap_m",
            "rhine_min_gap_m",
            "max_string_stability_ratio",
            "max_string_stability_ptp_ratio",
            "max_rms_power_rate_w_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {value}")
        low, high = self.sine_settled_gap_m
        if not (len(self.sine_settled_gap_m) == 2 and 0 <= low <= high < math.inf):
            raise ConfigError(
                f"sine_settled_gap_m must be an ordered pair (low, high), got "
                f"{self.sine_settled_gap_m}"
            )
        if not self.controller or self.controller == self.baseline:
            raise ConfigError(
                f"controller and baseline must be two controllers, got {self.controller!r} "
                f"and {self.baseline!r}"
            )


@dataclass(frozen=True)
class ValidationReport:
    """The tables of one validate report folder.

    Parameters
    ----------
    name
        The report (its folder), as the targets table names it.
    metrics
        ``metrics.csv``.
    ar1_episodes
        ``ar1_episodes.csv`` (``None``: no AR(1) scenario).
    variants
        ``variants.csv`` (``None``: no variants).
    seed
        The seed of the AR(1) episodes and variant draws (``None``: not recorded; the report
        then counts as a batch of its own).
    idm_law
        How the report's IDM baselines differ from validate's default, in words (``None``:
        they do not, or it is not recorded): the Done-when's reward target is against the
        default IDM.
    """

    name: str
    metrics: pd.DataFrame
    ar1_episodes: pd.DataFrame | None = None
    variants: pd.DataFrame | None = None
    seed: int | None = None
    idm_law: str | None = None


def check_targets(reports: Sequence[ValidationReport], config: TargetConfig) -> pd.DataFrame:
    """Every target of issue 17 on the reports, one row each.

    Parameters
    ----------
    reports
        The validate reports (one may hold the cases and variants, others AR(1) batches).
    config
        The thresholds.

    Returns
    -------
    pandas.DataFrame
        ``target``, ``requirement``, ``status`` (:data:`PASS`, :data:`FAIL` or
        :data:`NOT_MEASURED`), ``value`` (the figure compared, NaN where none), ``measured``
        (what was measured, in words) and ``reports`` (where).
    """
    if not reports:
        raise ConfigError("targets need at least one validate report")
    batches = ar1_batches(reports, config)
    rows = [
        _cases_safe(reports, config),
        _variants_safe(reports, config),
        _ar1_safe(batches, config, avoidable_only=False),
        _ar1_safe(batches, config, avoidable_only=True),
        _ar1_min_gap(batches, config),
        _sine_settled_gap(reports, config),
        _rhine_min_gap(reports, config),
        _platoon(reports, config),
        _rms_power_rate(reports, batches, config),
        _ar1_reward(batches, config),
    ]
    return pd.DataFrame(rows, columns=list(COLUMNS))


def with_baseline(reports: Sequence[ValidationReport], config: TargetConfig) -> pd.DataFrame:
    """:func:`check_targets` of the controller, with the baseline's beside it.

    The baseline is checked on the same reports against the same thresholds, so a target
    that the baseline misses too (in the same episodes) shows as such. Its ``status``,
    ``value`` and ``measured`` come as ``baseline_status``, ``baseline_value`` and
    ``baseline_measured``; the reward target compares the two, so the baseline has none
    there (empty status).
    """
    table = check_targets(reports, config)
    swapped = replace(config, controller=config.baseline, baseline=config.controller)
    other = check_targets(reports, swapped).set_index("target")
    for column in ("status", "value", "measured"):
        table[f"baseline_{column}"] = table["target"].map(other[column])
    reward = table["target"] == "ar1_reward"
    table.loc[reward, "baseline_status"] = ""
    table.loc[reward, "baseline_value"] = math.nan
    table.loc[reward, "baseline_measured"] = "(the comparison itself)"
    return table


def ar1_batches(
    reports: Sequence[ValidationReport], config: TargetConfig
) -> list[tuple[ValidationReport, pd.DataFrame]]:
    """The reports' AR(1) batches of the controller, one per seed (the first report's).

    A report whose seed is not recorded is a batch of its own. Each batch comes with its
    episodes of ``config.controller``.
    """
    out: list[tuple[ValidationReport, pd.DataFrame]] = []
    seen: set[int] = set()
    for report in reports:
        if report.ar1_episodes is None:
            continue
        episodes = _of(report.ar1_episodes, config.controller)
        if episodes.empty or (report.seed is not None and report.seed in seen):
            continue
        if report.seed is not None:
            seen.add(report.seed)
        out.append((report, episodes))
    return out


def _row(
    target: str, requirement: str, status: str, value: float, measured: str, where: Sequence[str]
) -> dict[str, object]:
    values = (target, requirement, status, value, measured, ", ".join(dict.fromkeys(where)))
    return dict(zip(COLUMNS, values, strict=True))


def _status(failed: bool, enough: bool) -> str:
    return FAIL if failed else PASS if enough else NOT_MEASURED


def _of(table: pd.DataFrame, controller: str) -> pd.DataFrame:
    return table[table["controller"] == controller]


def _unsafe(table: pd.DataFrame) -> pd.Series:
    return (table["collided"] > 0) | (table["grounded"] > 0)


def _case_rows(
    reports: Sequence[ValidationReport], scenario: str, controller: str
) -> list[tuple[str, pd.DataFrame]]:
    """(report name, rows) of a default case, from every report that ran it."""
    found = []
    for report in reports:
        rows = _of(report.metrics, controller)
        rows = rows[rows["scenario"] == scenario]
        if not rows.empty:
            found.append((report.name, rows))
    return found


def _cases_safe(reports: Sequence[ValidationReport], config: TargetConfig) -> dict[str, object]:
    failed, missing, where = [], [], []
    for scenario in CASES:
        found = _case_rows(reports, scenario, config.controller)
        if not found:
            missing.append(scenario)
        for name, rows in found:
            where.append(name)
            if _unsafe(rows).any():
                failed.append(f"{scenario} ({name})")
    measured = (
        ("collides or grounds in " + ", ".join(failed)) if failed else "no collision or grounding"
    ) + (f"; not run: {', '.join(missing)}" if missing else "")
    return _row(
        "cases_safe",
        "no collision or grounding in the default sine, rhine, platoon and replay cases",
        _status(bool(failed), not missing),
        float(len(failed)),
        measured,
        where,
    )


def _variants_safe(reports: Sequence[ValidationReport], config: TargetConfig) -> dict[str, object]:
    counts = dict.fromkeys(VARIED, 0)
    failures = dict.fromkeys(VARIED, 0)
    seen: set[int] = set()
    where = []
    for report in reports:
        if report.variants is None or (report.seed is not None and report.seed in seen):
            continue
        if report.seed is not None:
            seen.add(report.seed)
        rows = _of(report.variants, config.controller)
        for scenario in VARIED:
            block = rows[rows["scenario"] == scenario]
            if block.empty:
                continue
            per_variant = _unsafe(block).groupby(block["variant"]).any()
            counts[scenario] += len(per_variant)
            failures[scenario] += int(per_variant.sum())
            where.append(report.name)
    measured = "; ".join(
        f"{scenario}: {failures[scenario]} of {counts[scenario]} collide or ground"
        for scenario in VARIED
    )
    enough = all(counts[s] >= config.min_variants for s in VARIED)
    return _row(
        "variants_safe",
        f"no collision or grounding in any of {config.min_variants} variants of each of "
        "sine, rhine and platoon",
        _status(sum(failures.values()) > 0, enough),
        float(sum(failures.values())),
        measured,
        where,
    )


def _full_batches(
    batches: Sequence[tuple[ValidationReport, pd.DataFrame]], config: TargetConfig
) -> int:
    return sum(len(episodes) >= config.ar1_batch_episodes for _, episodes in batches)


def _batch_words(batches: Sequence[tuple[ValidationReport, pd.DataFrame]]) -> str:
    sizes = ", ".join(
        f"{len(episodes)} at seed {report.seed if report.seed is not None else '?'}"
        for report, episodes in batches
    )
    return f"{len(batches)} batch(es) ({sizes})" if batches else "no AR(1) batch"


def _ar1_safe(
    batches: Sequence[tuple[ValidationReport, pd.DataFrame]],
    config: TargetConfig,
    avoidable_only: bool,
) -> dict[str, object]:
    target, requirement = (
        ("ar1_safe_avoidable", AVOIDABLE_REQUIREMENT)
        if avoidable_only
        else (
            "ar1_safe",
            f"no collision or grounding in {config.ar1_batches} AR(1) batches of "
            f"{config.ar1_batch_episodes} episodes at distinct seeds",
        )
    )
    where = [report.name for report, _ in batches]
    collided = grounded = unavoidable = 0
    for _, episodes in batches:
        if avoidable_only:
            if "unavoidable" not in episodes:
                measured = "a report without the unavoidable column (an older validate)"
                return _row(target, requirement, NOT_MEASURED, math.nan, measured, where)
            kept = episodes["unavoidable"] == 0
            unavoidable += int((~kept).sum())
            episodes = episodes[kept]
        collided += int(episodes["collided"].sum())
        grounded += int(episodes["grounded"].sum())
    measured = f"{_batch_words(batches)}: {collided} collisions, {grounded} groundings"
    if avoidable_only:
        measured += f" ({unavoidable} unavoidable episodes left out)"
    enough = _full_batches(batches, config) >= config.ar1_batches
    failures = collided + grounded
    return _row(
        target, requirement, _status(failures > 0, enough), float(failures), measured, where
    )


def _ar1_min_gap(
    batches: Sequence[tuple[ValidationReport, pd.DataFrame]], config: TargetConfig
) -> dict[str, object]:
    requirement = (
        f"AR(1) least gap at least {config.ar1_min_gap_m:g} m in every episode "
        f"(the study: {config.ar1_study_min_gap_m:g} m)"
    )
    if not batches:
        return _row("ar1_min_gap", requirement, NOT_MEASURED, math.nan, "no AR(1) batch", [])
    gaps = pd.concat([episodes["min_gap_m"] for _, episodes in batches], ignore_index=True)
    least = float(gaps.min())
    below = int((gaps < config.ar1_min_gap_m).sum())
    below_study = int((gaps < config.ar1_study_min_gap_m).sum())
    measured = (
        f"{_batch_words(batches)}: least {least:.1f} m; {below} episodes below "
        f"{config.ar1_min_gap_m:g} m, {below_study} below {config.ar1_study_min_gap_m:g} m, "
        f"of {len(gaps)}"
    )
    return _row(
        "ar1_min_gap",
        requirement,
        _status(below > 0, _full_batches(batches, config) >= config.ar1_batches),
        least,
        measured,
        [r.name for r, _ in batches],
    )


def _default_case(
    reports: Sequence[ValidationReport], scenario: str, config: TargetConfig
) -> tuple[str, pd.DataFrame] | None:
    found = _case_rows(reports, scenario, config.controller)
    return found[0] if found else None


def _sine_settled_gap(
    reports: Sequence[ValidationReport], config: TargetConfig
) -> dict[str, object]:
    low, high = config.sine_settled_gap_m
    requirement = f"settled gap of the default sine case between {low:g} and {high:g} m"
    found = _default_case(reports, "sine", config)
    if found is None:
        return _row("sine_settled_gap", requirement, NOT_MEASURED, math.nan, "not run", [])
    name, rows = found
    gap = float(rows["settled_gap_m"].iloc[0])
    return _row(
        "sine_settled_gap",
        requirement,
        _status(not low <= gap <= high, True),
        gap,
        f"{gap:.1f} m",
        [name],
    )


def _rhine_min_gap(reports: Sequence[ValidationReport], config: TargetConfig) -> dict[str, object]:
    requirement = f"least gap of the default Rhine case at least {config.rhine_min_gap_m:g} m"
    found = _default_case(reports, "rhine", config)
    if found is None:
        return _row("rhine_min_gap", requirement, NOT_MEASURED, math.nan, "not run", [])
    name, rows = found
    gap = float(rows["min_gap_m"].min())
    return _row(
        "rhine_min_gap",
        requirement,
        _status(gap < config.rhine_min_gap_m, True),
        gap,
        f"{gap:.1f} m",
        [name],
    )


def _platoon(reports: Sequence[ValidationReport], config: TargetConfig) -> dict[str, object]:
    requirement = (
        f"every follower of the default platoon: spread ratio at most "
        f"{config.max_string_stability_ratio:g}, peak-to-peak ratio at most "
        f"{config.max_string_stability_ptp_ratio:g}"
    )
    found = _default_case(reports, "platoon", config)
    if found is None:
        return _row("platoon_string_stability", requirement, NOT_MEASURED, math.nan, "not run", [])
    name, rows = found
    ratio, ptp = rows["string_stability_ratio"], rows["string_stability_ptp_ratio"]
    if ratio.isna().all() or ptp.isna().all():
        return _row(
            "platoon_string_stability",
            requirement,
            NOT_MEASURED,
            math.nan,
            "no string-stability ratios in the platoon rows",
            [name],
        )
    worst_ratio, worst_ptp = int(ratio.to_numpy().argmax()), int(ptp.to_numpy().argmax())
    followers = rows["follower"].to_numpy()
    failed = bool(
        (ratio > config.max_string_stability_ratio).any()
        or (ptp > config.max_string_stability_ptp_ratio).any()
    )
    measured = (
        f"largest spread ratio {ratio.max():.3f} (follower {followers[worst_ratio]}), "
        f"largest peak-to-peak ratio {ptp.max():.3f} (follower {followers[worst_ptp]}), "
        f"{len(rows)} followers"
    )
    return _row(
        "platoon_string_stability",
        requirement,
        _status(failed, True),
        float(max(ratio.max(), ptp.max())),
        measured,
        [name],
    )


def _rms_power_rate(
    reports: Sequence[ValidationReport],
    batches: Sequence[tuple[ValidationReport, pd.DataFrame]],
    config: TargetConfig,
) -> dict[str, object]:
    limit = config.max_rms_power_rate_w_s
    runs: list[tuple[float, str, str]] = []  # (RMS rate W/s, run, report) of every run
    for scenario in CASES:
        for name, rows in _case_rows(reports, scenario, config.controller):
            runs += [(float(r), scenario, name) for r in rows["rms_power_rate_w_s"]]
    for report, episodes in batches:
        runs += [
            (float(r), f"ar1 episode {e}", report.name)
            for r, e in zip(episodes["rms_power_rate_w_s"], episodes["episode"], strict=True)
        ]
    for report in reports:
        if report.variants is not None:
            rows = _of(report.variants, config.controller)
            runs += [
                (float(r), f"{s} variant {v}", report.name)
                for r, s, v in zip(
                    rows["rms_power_rate_w_s"], rows["scenario"], rows["variant"], strict=True
                )
            ]
    requirement = (
        f"RMS rate of change of the engine power at most {limit / 1000:g} kW/s in every run"
    )
    runs = [run for run in runs if math.isfinite(run[0])]
    if not runs:
        return _row("rms_power_rate", requirement, NOT_MEASURED, math.nan, "no runs", [])
    rate, run, name = max(runs)
    above = sum(r > limit for r, _, _ in runs)
    ran_all = all(_case_rows(reports, s, config.controller) for s in CASES) and bool(batches)
    measured = f"largest {rate / 1000:.2f} kW/s ({run}, {name}); {above} of {len(runs)} runs above"
    return _row(
        "rms_power_rate",
        requirement,
        _status(above > 0, ran_all),
        rate,
        measured,
        [n for _, _, n in runs],
    )


def _ar1_reward(
    batches: Sequence[tuple[ValidationReport, pd.DataFrame]], config: TargetConfig
) -> dict[str, object]:
    requirement = (
        f"AR(1) mean study reward at least the {config.baseline}'s on the same episodes, "
        "every batch"
    )
    shares, words, where = [], [], []
    for report, _ in batches:
        rows = report.metrics[report.metrics["scenario"] == "ar1"]
        own = _of(rows, config.controller)["mean_study_reward"]
        base = _of(rows, config.baseline)["mean_study_reward"]
        if own.empty or base.empty:
            words.append(f"seed {report.seed}: no {config.baseline} run")
            continue
        share = float(own.iloc[0] / base.iloc[0] - 1.0)
        shares.append(share)
        words.append(f"{share:+.2%} at seed {report.seed if report.seed is not None else '?'}")
        where.append(report.name)
    failed = any(s < 0 for s in shares)
    enough = len(shares) == len(batches) and _full_batches(batches, config) >= config.ar1_batches
    return _row(
        "ar1_reward",
        requirement,
        _status(failed, enough),
        min(shares) if shares else math.nan,
        ("against the " + config.baseline + ": " + ", ".join(words)) if words else "no AR(1) batch",
        where,
    )


def targets_markdown(
    table: pd.DataFrame, reports: Sequence[ValidationReport], config: TargetConfig
) -> str:
    """``targets.md``: the reports read, the counts, then one line per target.

    The status columns are headed by the controllers' names; with :func:`with_baseline`'s
    columns, the baseline's status and figures come beside.
    """
    lines = ["# Issue 17 targets", "", "Reports read:", ""]
    for report in reports:
        seed = report.seed if report.seed is not None else "not recorded"
        law = f"; **its IDM is not validate's default: {report.idm_law}**" if report.idm_law else ""
        lines.append(f"- `{report.name}` (seed {seed}{law})")
    counts = table["status"].value_counts()
    lines += [
        "",
        f"{config.controller}: {counts.get(PASS, 0)} pass, {counts.get(FAIL, 0)} fail, "
        f"{counts.get(NOT_MEASURED, 0)} not measured.",
        "",
    ]
    columns = ["target", "requirement", "status", "measured"]
    if "baseline_status" in table:
        columns += ["baseline_status", "baseline_measured"]
    headers = {
        "status": config.controller,
        "baseline_status": config.baseline,
        "baseline_measured": f"{config.baseline}: measured",
    }
    lines.append("| " + " | ".join(headers.get(c, c) for c in columns) + " |")
    lines.append("|" + " --- |" * len(columns))
    for _, row in table.iterrows():
        cells = [
            f"**{row[c]}**" if c.endswith("status") and row[c] == FAIL else str(row[c])
            for c in columns
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
