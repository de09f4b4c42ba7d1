"""The targets job: read validate report folders, check issue 17's targets, write the table.

Writes ``targets.csv`` (one row per target, :func:`ais_follow.validation.targets.check_targets`)
and ``targets.md`` into the output folder, together (both new, or both as they were).
:func:`pass_chance_report` writes ``pass_chance.csv`` and ``pass_chance.md`` the same way: the
chance that a fresh set of AR(1) batches passes the targets
(:mod:`ais_follow.validation.pass_chance`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ais_follow.atomic import output_set
from ais_follow.configs import load_config
from ais_follow.errors import ConfigError
from ais_follow.validation.config import ValidateConfig
from ais_follow.validation.job import SETTINGS_FILE
from ais_follow.validation.pass_chance import (
    ChanceConfig,
    chance_markdown,
    chance_table,
    pooled_episodes,
    versus_markdown,
    versus_table,
)
from ais_follow.validation.targets import (
    TargetConfig,
    ValidationReport,
    check_targets,
    targets_markdown,
    with_baseline,
)

METRICS_COLUMNS = (
    "scenario",
    "controller",
    "follower",
    "collided",
    "grounded",
    "min_gap_m",
    "settled_gap_m",
    "rms_power_rate_w_s",
    "mean_study_reward",
)
"""Columns every report table must have (``variants.csv`` a ``variant`` column too)."""


def _read_table(path: Path, required: Sequence[str]) -> pd.DataFrame:
    try:
        table = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ConfigError(f"{path}: cannot read as a validate table: {exc}") from exc
    missing = [c for c in required if c not in table]
    if missing:
        raise ConfigError(f"{path}: not a validate table, missing column(s) {missing}")
    return table


def read_report(folder: str | Path) -> ValidationReport:
    """The tables of a validate report folder, and its seed from ``validate.toml``.

    ``metrics.csv`` is required; ``ar1_episodes.csv`` and ``variants.csv`` are read where the
    run wrote them. A folder without ``validate.toml`` (written by validate since the targets
    command came) has no recorded seed.
    """
    folder = Path(folder)
    metrics_path = folder / "metrics.csv"
    if not metrics_path.exists():
        raise ConfigError(f"{folder}: no metrics.csv (not a validate report folder)")
    metrics = _read_table(metrics_path, METRICS_COLUMNS)
    episodes_path, variants_path = folder / "ar1_episodes.csv", folder / "variants.csv"
    episodes = (
        _read_table(episodes_path, (*METRICS_COLUMNS, "episode"))
        if episodes_path.exists()
        else None
    )
    variants = (
        _read_table(variants_path, (*METRICS_COLUMNS, "variant"))
        if variants_path.exists()
        else None
    )
    settings_path = folder / SETTINGS_FILE
    settings = load_config(ValidateConfig, settings_path) if settings_path.exists() else None
    seed = settings.seed if settings is not None else None
    return ValidationReport(str(folder), metrics, episodes, variants, seed, idm_law(settings))


def idm_law(settings: ValidateConfig | None) -> str | None:
    """How a report's IDM baselines differ from validate's default, in words (``None``: not)."""
    if settings is None:
        return None
    changes = []
    if settings.idm_time_gap_s is not None:
        changes.append(f"time gap {settings.idm_time_gap_s:g} s")
    if settings.idm_desired_speed_ms is not None:
        changes.append(f"desired speed {settings.idm_desired_speed_ms:g} m/s")
    return ", ".join(changes) or None


def targets_report(
    folders: Sequence[str | Path], out: str | Path, config: TargetConfig | None = None
) -> pd.DataFrame:
    """Check issue 17's targets on validate report folders; write targets.csv and targets.md.

    Parameters
    ----------
    folders
        Validate report folders (e.g. one with every scenario and ``--variants 50``, two
        more with ``--scenarios ar1`` at other seeds).
    out
        Output folder.
    config
        Thresholds (default :class:`TargetConfig`).

    Returns
    -------
    pandas.DataFrame
        The targets table; where the baseline ran in any report, with its status and figures
        beside (:func:`ais_follow.validation.targets.with_baseline`).
    """
    config = config or TargetConfig()
    reports = [read_report(folder) for folder in folders]
    ran_baseline = any((r.metrics["controller"] == config.baseline).any() for r in reports)
    table = (with_baseline if ran_baseline else check_targets)(reports, config)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with output_set() as outputs:
        table.to_csv(outputs.stage(out / "targets.csv"), index=False)
        outputs.stage(out / "targets.md").write_text(
            targets_markdown(table, reports, config), encoding="utf-8"
        )
    return table


def pass_chance_report(
    folders: Sequence[str | Path],
    out: str | Path,
    targets: TargetConfig | None = None,
    config: ChanceConfig | None = None,
    versus: Sequence[str | Path] = (),
) -> pd.DataFrame:
    """The chance of passing the AR(1) targets on a fresh set; write pass_chance.csv and .md.

    Parameters
    ----------
    folders
        Validate report folders with AR(1) episodes (a large screening batch, or several at
        distinct seeds, pooled).
    out
        Output folder.
    targets
        Thresholds and batch sizes (default :class:`TargetConfig`).
    config
        Draws, resamples, level and seed (default :class:`ChanceConfig`).
    versus
        Reports of another controller at the same seeds (e.g. the same actor behind another
        guard): the difference of the chances on the same drawn sets, with its paired
        interval, is written too (``pass_chance_versus.csv``, a section of the markdown).

    Returns
    -------
    pandas.DataFrame
        :func:`ais_follow.validation.pass_chance.chance_table`.
    """
    targets, config = targets or TargetConfig(), config or ChanceConfig()
    reports = [read_report(folder) for folder in folders]
    controller, baseline, names = pooled_episodes(reports, targets)
    table = chance_table(controller, baseline, targets, config)
    markdown = chance_markdown(table, names, targets)
    compared = None
    if versus:
        other, other_baseline, other_names = pooled_episodes(
            [read_report(folder) for folder in versus], targets
        )
        compared = versus_table((controller, baseline), (other, other_baseline), targets, config)
        markdown += versus_markdown(compared, names, other_names)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with output_set() as outputs:
        table.to_csv(outputs.stage(out / "pass_chance.csv"), index=False)
        if compared is not None:
            compared.to_csv(outputs.stage(out / "pass_chance_versus.csv"), index=False)
        outputs.stage(out / "pass_chance.md").write_text(markdown, encoding="utf-8")
    if compared is None:  # a comparison an earlier run left is not this run's
        (out / "pass_chance_versus.csv").unlink(missing_ok=True)
    return table
