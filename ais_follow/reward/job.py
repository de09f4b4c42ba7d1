"""The fit-reward job: events in, ``reward.toml`` (and a time-gap figure) out.

Reads one or more per-sample event files written by ``aisfollow extract``, fits the time-gap
distribution (see :mod:`ais_follow.reward.fit`), and writes the reward configuration that
``aisfollow train`` reads. Nothing is written when the data cannot support a fit.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from ais_follow import __version__
from ais_follow.atomic import output_set
from ais_follow.errors import InputError
from ais_follow.paths import check_outputs
from ais_follow.reward.config import LENGTH_CLASSES_M, FitOptions
from ais_follow.reward.fit import (
    FitError,
    LognormalFit,
    bootstrap_ci,
    fit_capped_lognormal,
    fit_lognormal,
    fit_truncated_lognormal,
    goodness_of_fit,
    in_range,
    sample_bounds,
)
from ais_follow.reward.function import FORMULA

REQUIRED_COLUMNS = ("event_id", "time_gap_s")
MIN_EVENTS_FOR_CI = 20


def read_events(paths: Sequence[str | Path]) -> pd.DataFrame:
    """Read and concatenate per-sample event files (Parquet or CSV).

    Event ids are made unique across files (``file index`` and the file's own id).
    """
    frames = []
    for index, path in enumerate(map(Path, paths)):
        if not path.exists():
            raise InputError(path, "no such file")
        try:
            frame = pd.read_csv(path) if path.suffix.lower() == ".csv" else pd.read_parquet(path)
        except Exception as exc:
            raise InputError(path, f"cannot read the events table: {exc}") from exc
        missing = [c for c in REQUIRED_COLUMNS if c not in frame.columns]
        if missing:
            summary = {"n_samples", "median_time_gap_s"} <= set(frame.columns)
            hint = (
                "; this is extract's per-event summary (--summary): fit-reward reads its"
                " per-sample file (--out, events.parquet)"
                if summary
                else ""
            )
            raise InputError(path, f"missing required column(s) {missing}{hint}")
        if not pd.api.types.is_numeric_dtype(frame["time_gap_s"]):
            raise InputError(
                path,
                f"time_gap_s must be numbers (s), not {frame['time_gap_s'].dtype}",
                field="time_gap_s",
            )
        frame = frame.assign(event_key=[f"{index}:{e}" for e in frame["event_id"]])
        frames.append(frame)
    if not frames:
        raise InputError("<events>", "no events files given")
    return pd.concat(frames, ignore_index=True)


CAP_COLUMN = "time_gap_cap_s"
"""Per-sample upper bound of the time gap that extraction writes (``max_gap / v``), s."""


def _values(frame: pd.DataFrame, options: FitOptions) -> pd.DataFrame:
    """The time gaps to fit (per sample or per event) with their event keys and caps.

    ``cap_s`` is each value's upper bound ``min(t_max, time_gap_cap_s)``, s (``t_max``
    where the events carry no cap); per event, the median of its samples' bounds.
    """
    kept = frame.loc[in_range(frame["time_gap_s"].to_numpy(), options.t_max_s)]
    cap = kept[CAP_COLUMN].to_numpy(float) if CAP_COLUMN in kept else np.full(len(kept), np.nan)
    time_gap = kept["time_gap_s"].to_numpy(float)
    kept = kept.assign(cap_s=sample_bounds(time_gap, cap, options.t_max_s))
    if options.per == "event":
        kept = kept.groupby("event_key", as_index=False).agg(
            time_gap_s=("time_gap_s", "median"),
            cap_s=("cap_s", "median"),
            **{c: (c, "first") for c in ("direction", "follower_length_m") if c in kept},
        )
        kept["cap_s"] = np.maximum(kept["cap_s"], kept["time_gap_s"])
    return kept


def _fit_block(values: pd.DataFrame, options: FitOptions) -> dict[str, Any]:
    t = values["time_gap_s"].to_numpy(float)
    caps = {
        "plain": None,
        "truncated": np.full(len(t), options.t_max_s),
        "cap_aware": values["cap_s"].to_numpy(float),
    }
    fits = {
        "plain": fit_lognormal(t),
        "truncated": fit_truncated_lognormal(t, options.t_max_s),
        "cap_aware": fit_capped_lognormal(t, caps["cap_aware"]),
    }
    chosen = fits[options.fit]
    block: dict[str, Any] = {
        "mu": chosen.mu,
        "sigma": chosen.sigma,
        "fit": options.fit,
        "n_samples": len(t),
        "n_events": int(values["event_key"].nunique()),
        "mode_s": chosen.mode_s,
        "median_s": chosen.median_s,
        **{name: {"mu": fit.mu, "sigma": fit.sigma} for name, fit in fits.items()},
        "n_capped_below_t_max": int((caps["cap_aware"] < options.t_max_s).sum()),
    }
    if options.n_boot:
        ci = bootstrap_ci(
            t,
            values["event_key"].to_numpy(),
            options.n_boot,
            seed=options.seed,
            cap_s=caps[options.fit],
        )
        block["ci95"] = {"mu": ci["mu"], "sigma": ci["sigma"], "replicates": options.n_boot}
        if block["n_events"] < MIN_EVENTS_FOR_CI:
            block["ci95"]["warning"] = (
                f"only {block['n_events']} events: intervals from so few are not reliable"
            )
    block["goodness_of_fit"] = goodness_of_fit(t, chosen)
    return block


def _splits(values: pd.DataFrame, options: FitOptions) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if "direction" in options.by and "direction" in values:
        out["by_direction"] = {
            str(name): _fit_or_reason(group, options) for name, group in values.groupby("direction")
        }
    if "length" in options.by and "follower_length_m" in values:
        classes = pd.cut(values["follower_length_m"], LENGTH_CLASSES_M, right=False)
        out["by_length"] = {
            _length_label(c.left, c.right): _fit_or_reason(group, options)
            for c, group in values.groupby(classes, observed=True)
        }
    return out


def _length_label(low: float, high: float) -> str:
    return f"{low:.0f}m+" if math.isinf(high) else f"{low:.0f}-{high:.0f}m"


def _fit_or_reason(values: pd.DataFrame, options: FitOptions) -> dict[str, Any]:
    try:
        block = _fit_block(values, options)
    except FitError as exc:
        return {"n_samples": len(values), "not_fitted": str(exc)}
    return {k: v for k, v in block.items() if k != "goodness_of_fit"}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def fit_reward(
    events: Sequence[str | Path],
    out: str | Path,
    *,
    plot: str | Path | None = None,
    options: FitOptions | None = None,
) -> dict[str, Any]:
    """Fit the time-gap distribution of extracted following samples and write reward.toml.

    Parameters
    ----------
    events
        Per-sample event files from ``aisfollow extract``.
    out
        The reward configuration (TOML).
    plot
        Optional PNG of the histogram with the fitted densities.
    options
        Fit settings.

    Returns
    -------
    dict
        The TOML content as a dict.

    Raises
    ------
    FitError
        No samples, no time gap inside the range, or fewer than 30 of them.
    InputError
        Missing or unreadable file, missing required columns.
    """
    options = options or FitOptions()
    paths = [Path(p) for p in events]
    check_outputs(paths, {"--out": out, "--plot": plot})
    frame = read_events(paths)
    names = ", ".join(str(path) for path in paths)
    if frame.empty:
        raise FitError(f"{names}: no following samples to fit (extract found no following)")
    values = _values(frame, options)
    finite = frame["time_gap_s"].notna()
    has_caps = CAP_COLUMN in frame
    if values.empty:
        raise FitError(
            f"{names}: no time gap in (0, {options.t_max_s:g}] s among {len(frame)} samples"
        )
    try:
        block = _fit_block(values, options)
    except FitError as exc:
        raise FitError(f"{names}: {exc}") from exc
    block["t_max_s"] = options.t_max_s
    block["per"] = options.per
    block["n_cut_above_t_max"] = int((frame.loc[finite, "time_gap_s"] > options.t_max_s).sum())
    block["n_without_time_gap"] = int((~finite).sum())
    block["n_non_positive"] = int((frame.loc[finite, "time_gap_s"] <= 0).sum())
    block["caps"] = (
        f"min(t_max, {CAP_COLUMN}) per sample"
        if has_caps
        else f"t_max only: the events carry no {CAP_COLUMN} (written by aisfollow extract)"
    )
    content: dict[str, Any] = {
        "time_gap": {**block, **_splits(values, options)},
        "provenance": {
            "inputs": [{"path": str(p), "sha256": _sha256(p)} for p in paths],
            "window_s": [0.0, options.t_max_s],
            "per": options.per,
            "aisfollow_version": __version__,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
        },
    }
    text = (
        "# Time-gap calibration written by aisfollow fit-reward; read by aisfollow train and\n"
        f"# validate (--reward). The law enters {FORMULA};\n"
        "# beta and any shaping are set by the training config, not here.\n"
    )
    with output_set() as outputs:  # reward.toml and the plot: all new or all old
        outputs.stage(out).write_text(text + tomli_w.dumps(content), encoding="utf-8")
        if plot is not None:
            figure = outputs.stage(plot)
            plot_time_gaps(values["time_gap_s"].to_numpy(float), block, options.t_max_s, figure)
    return content


def plot_time_gaps(
    t_s: np.ndarray, block: dict[str, Any], t_max_s: float, path: str | Path
) -> None:
    """Histogram of the time gap with the fitted lognormal(s), gamma and Weibull densities."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    grid = np.linspace(t_max_s / 1000, t_max_s, 600)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    ax.hist(t_s, bins=50, range=(0, t_max_s), density=True, color="0.8", label="extracted samples")
    plain = LognormalFit(block["plain"]["mu"], block["plain"]["sigma"], len(t_s))
    trunc = LognormalFit(block["truncated"]["mu"], block["truncated"]["sigma"], len(t_s))
    aware = LognormalFit(block["cap_aware"]["mu"], block["cap_aware"]["sigma"], len(t_s))
    gof = block["goodness_of_fit"]
    ax.plot(
        grid,
        plain.scipy.pdf(grid),
        "C0",
        lw=2,
        label=f"lognormal (mu {plain.mu:.2f}, sigma {plain.sigma:.2f})",
    )
    ax.plot(
        grid,
        trunc.scipy.pdf(grid) / trunc.scipy.cdf(t_max_s),  # the density of the cut data
        "C0--",
        lw=1.5,
        label=f"lognormal, truncation-aware (mu {trunc.mu:.2f}, sigma {trunc.sigma:.2f}), "
        "on the range",
    )
    ax.plot(
        grid,
        aware.scipy.pdf(grid),
        "k",
        lw=1.5,
        label=f"lognormal, cap-aware (mu {aware.mu:.2f}, sigma {aware.sigma:.2f}): the law "
        "before the caps",
    )
    ax.plot(
        grid,
        stats.gamma(gof["gamma_shape"], scale=gof["gamma_scale_s"]).pdf(grid),
        "C1:",
        label="gamma",
    )
    ax.plot(
        grid,
        stats.weibull_min(gof["weibull_shape"], scale=gof["weibull_scale_s"]).pdf(grid),
        "C2:",
        label="Weibull",
    )
    ax.set_xlabel("bow-stern time gap T (s)")
    ax.set_ylabel("density (1/s)")
    ax.set_title(
        f"Time gap of {block['n_samples']:,} following samples in {block['n_events']:,} events"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)
