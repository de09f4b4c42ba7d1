"""``aisfollow``: the command line. Each command parses options and calls the library."""

from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import pandas as pd
import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ais_follow import __version__
from ais_follow.errors import AisFollowError, ConfigError
from ais_follow.events.core import ExtractConfig, ExtractCounts
from ais_follow.events.job import DEFAULT_AXIS, DEFAULT_PROFILE, run_extract
from ais_follow.ingest.cleaning import CleaningConfig
from ais_follow.ingest.job import IngestOptions, IngestReport, expand_inputs, ingest
from ais_follow.ingest.readers import FORMATS, load_column_map
from ais_follow.reward.job import FitOptions, fit_reward
from ais_follow.river.axis import load_axis
from ais_follow.river.profile import load_profile
from ais_follow.scale.dask_engine import DaskOptions, dask_client, extract_dask, ingest_dask
from ais_follow.synth.job import SynthConfig, synthesise
from ais_follow.synth.traffic import TrafficConfig

app = typer.Typer(
    name="aisfollow",
    help="From inland AIS tracks to a calibrated, trained and validated vessel-following "
    "controller.",
    no_args_is_help=True,
    rich_markup_mode="markdown",
)
console = Console(stderr=True)


def _fail(error: Exception) -> typer.Exit:
    console.print(f"[bold red]error:[/] {error}", soft_wrap=True, highlight=False)
    return typer.Exit(code=2)


def _parse_time(text: str | None, option: str) -> pd.Timestamp | None:
    if text is None:
        return None
    try:
        stamp = pd.Timestamp(text)
    except ValueError as exc:
        raise typer.BadParameter(f"not an ISO 8601 time: {text!r}", param_hint=option) from exc
    return stamp.tz_localize("UTC") if stamp.tzinfo is None else stamp.tz_convert("UTC")


def _parse_bbox(text: str | None) -> tuple[float, float, float, float] | None:
    if text is None:
        return None
    try:
        west, south, east, north = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise typer.BadParameter(
            f"expected W,S,E,N in degrees, got {text!r}", param_hint="--bbox"
        ) from exc
    return west, south, east, north


def _progress(quiet: bool) -> Progress:
    """A transient progress bar on standard error (silent with ``--quiet``)."""
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=console,
        disable=quiet,
        transient=True,
    )


ENGINES = ("pandas", "dask")

EngineOption = Annotated[
    str,
    typer.Option(
        help="`pandas` (in memory, one process) or `dask` (a local or remote Dask cluster)."
    ),
]
WorkersOption = Annotated[
    int | None,
    typer.Option(help="Dask engine: worker processes of the local cluster (default: cores)."),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(help="Dask engine: address of an existing scheduler, e.g. tcp://host:8786."),
]


def _check_engine(engine: str, workers: int | None, scheduler: str | None) -> None:
    if engine not in ENGINES:
        raise typer.BadParameter(
            f"{engine!r}; expected one of {', '.join(ENGINES)}", param_hint="--engine"
        )
    if engine == "pandas" and (workers is not None or scheduler is not None):
        raise typer.BadParameter(
            "--workers and --scheduler need --engine dask", param_hint="--engine"
        )


def _stage_progress(progress: Progress) -> Callable[[str, int, int], None]:
    """A Dask-engine step callback that shows each stage's tasks done."""
    tasks: dict[str, TaskID] = {}

    def step(stage: str, done: int, total: int) -> None:
        if stage not in tasks:
            tasks[stage] = progress.add_task(stage, total=max(total, 1))
        progress.update(tasks[stage], completed=done)

    return step


def _version(value: bool) -> None:
    if value:
        typer.echo(f"aisfollow {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print version.")
    ] = False,
) -> None:
    """From inland AIS tracks to a calibrated, trained and validated vessel-following controller."""


def print_report(report: IngestReport) -> None:
    """Print the cleaning report as tables (to standard error)."""
    table = Table(title="Cleaning report", show_lines=False)
    table.add_column("what")
    table.add_column("reason")
    table.add_column("rows", justify="right")
    table.add_row("rows in", "", f"{report.rows_in:,}")
    for reason, count in report.dropped.items():
        table.add_row("dropped", reason, f"{count:,}")
    table.add_row("rows out", "", f"{report.rows_out:,}", style="bold")
    for reason, count in report.altered.items():
        table.add_row("altered", reason, f"{count:,}", style="dim")
    for problem, count in report.bad_lines["by_problem"].items():
        table.add_row("bad lines", problem, f"{count:,}", style="yellow")
    console.print(table)
    console.print(
        f"{report.rows_out:,} rows of {report.vessels_out:,} vessels written to {report.output}"
    )


@app.command("ingest")
def ingest_command(
    inputs: Annotated[
        list[Path],
        typer.Argument(help="AIS files or folders (NMEA, DMA, MarineCadastre, CSV, Parquet)."),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output tracks, Parquet.")],
    report: Annotated[
        Path | None, typer.Option("--report", help="Write the cleaning report as JSON here.")
    ] = None,
    fmt: Annotated[
        str, typer.Option("--format", help=f"Input format: {'|'.join(FORMATS)}.")
    ] = "auto",
    columns: Annotated[
        Path | None,
        typer.Option("--columns", help="Column map (TOML) for generic CSV or Parquet input."),
    ] = None,
    start: Annotated[str | None, typer.Option(help="Keep reports at or after (ISO, UTC).")] = None,
    end: Annotated[str | None, typer.Option(help="Keep reports before (ISO, UTC).")] = None,
    bbox: Annotated[str | None, typer.Option(help="Keep reports inside W,S,E,N (deg).")] = None,
    assume_time: Annotated[
        str | None,
        typer.Option(help="Time for NMEA records with no time information (ISO, UTC)."),
    ] = None,
    max_speed: Annotated[
        float, typer.Option(help="Implied speed (m/s) above which a report is a jump.")
    ] = 15.0,
    max_bad_fraction: Annotated[
        float, typer.Option(help="Share of bad lines above which a file is an error.")
    ] = 0.5,
    engine: EngineOption = "pandas",
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar or tables.")
    ] = False,
) -> None:
    """Read AIS files, clean them, and write canonical tracks plus a cleaning report.

    Every dropped or altered row is counted by reason in the report. With `--engine dask`
    the files are read in parallel on a Dask cluster and `--out` is a folder of Parquet
    parts (one per vessel bucket) with the same rows.

    **Example**

        aisfollow ingest day.nmea dma_2024-05-01.csv --out tracks.parquet --report cleaning.json

        aisfollow ingest archive/2024-05/ --out tracks_2024-05 --engine dask --workers 2
    """
    _check_engine(engine, workers, scheduler)
    if fmt not in FORMATS:
        raise typer.BadParameter(
            f"{fmt!r}; expected one of {', '.join(FORMATS)}", param_hint="--format"
        )
    try:
        files = expand_inputs(inputs)
        options = IngestOptions(
            format=fmt,
            column_map=load_column_map(columns) if columns else None,
            assume_time=_parse_time(assume_time, "--assume-time"),
            cleaning=CleaningConfig(
                max_speed_ms=max_speed,
                start=_parse_time(start, "--start"),
                end=_parse_time(end, "--end"),
                bbox=_parse_bbox(bbox),
            ),
            max_bad_fraction=max_bad_fraction,
        )
        if engine == "dask":
            with (
                _progress(quiet) as progress,
                dask_client(DaskOptions(workers=workers, scheduler=scheduler)) as client,
            ):
                result = ingest_dask(
                    files,
                    out,
                    client,
                    report_path=report,
                    options=options,
                    step=_stage_progress(progress),
                )
        else:
            with _progress(quiet) as progress:
                task = progress.add_task("reading", total=len(files))

                def advance(file_index: int, fraction: float) -> None:
                    progress.update(
                        task,
                        completed=file_index + fraction,
                        description=f"reading {files[file_index].name}",
                    )

                result = ingest(files, out, report_path=report, options=options, progress=advance)
    except AisFollowError as error:
        raise _fail(error) from None
    if not quiet:
        print_report(result)


def print_extract(counts: ExtractCounts, out: Path) -> None:
    """Print the extraction counts as a table (to standard error)."""
    table = Table(title="Following-event extraction")
    table.add_column("what")
    table.add_column("reason")
    table.add_column("count", justify="right")
    table.add_row("reports in", "", f"{counts.reports_in:,}")
    table.add_row("grid samples", "", f"{counts.grid_samples:,}")
    for reason, count in counts.dropped.items():
        if count:
            table.add_row("not following", reason, f"{count:,}", style="dim")
    for reason, count in counts.flagged.items():
        if count:
            table.add_row("flagged", reason, f"{count:,}", style="yellow")
    table.add_row("following samples", "", f"{counts.following_samples:,}", style="bold")
    table.add_row("events", "", f"{counts.events:,}", style="bold")
    console.print(table)
    console.print(f"samples written to {out}")


@app.command("extract")
def extract_command(
    inputs: Annotated[
        list[Path], typer.Argument(help="tracks.parquet from `ingest`, or raw AIS files.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Samples (Parquet, or .csv).")],
    axis: Annotated[Path, typer.Option(help="River axis (GeoJSON, GPKG, SHP).")] = DEFAULT_AXIS,
    profile: Annotated[Path, typer.Option(help="River profile (CSV, Parquet).")] = DEFAULT_PROFILE,
    summary: Annotated[
        Path | None, typer.Option(help="Per-event summary (.csv or Parquet).")
    ] = None,
    report: Annotated[Path | None, typer.Option(help="Counts by reason, JSON.")] = None,
    from_km: Annotated[float | None, typer.Option(help="Keep followers from this km.")] = None,
    to_km: Annotated[float | None, typer.Option(help="Keep followers up to this km.")] = None,
    start: Annotated[str | None, typer.Option(help="Keep samples at or after (ISO).")] = None,
    end: Annotated[str | None, typer.Option(help="Keep samples before (ISO).")] = None,
    grid: Annotated[float, typer.Option(help="Time grid step, s.")] = 10.0,
    max_interp_gap: Annotated[
        float, typer.Option(help="Largest report gap interpolated across, s.")
    ] = 60.0,
    max_speed_diff: Annotated[
        float, typer.Option(help="Largest follower-leader speed difference, m/s.")
    ] = 0.2,
    max_gap: Annotated[float, typer.Option(help="Largest bow-to-stern gap, m.")] = 3000.0,
    engine: EngineOption = "pandas",
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    partition_hours: Annotated[
        float, typer.Option(help="Dask engine: length of the time partitions, h.")
    ] = 6.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress or tables.")] = False,
) -> None:
    r"""Detect vessel-following events and their gaps and time gaps.

    A follower follows a leader when both travel the same way, their hulls overlap
    laterally and their speeds differ by less than `--max-speed-diff`. Every grid sample
    that is not a following sample is counted by reason in `--report`.

    **Example**

        aisfollow extract tracks.parquet --out events.parquet --summary events.csv \
            --from-km 528 --to-km 588

        aisfollow extract tracks_2024-05/ --out events.parquet --engine dask --workers 2
    """
    _check_engine(engine, workers, scheduler)
    try:
        config = ExtractConfig(
            grid_s=grid,
            max_interp_gap_s=max_interp_gap,
            max_speed_diff_ms=max_speed_diff,
            max_gap_m=max_gap,
            from_km=from_km,
            to_km=to_km,
            start=_parse_time(start, "--start"),
            end=_parse_time(end, "--end"),
        )
        paths = {
            "axis_path": axis,
            "profile_path": profile,
            "summary_path": summary,
            "report_path": report,
        }
        if engine == "dask":
            options = DaskOptions(
                workers=workers, scheduler=scheduler, partition_hours=partition_hours
            )
            with _progress(quiet) as progress, dask_client(options) as client:
                result = extract_dask(
                    inputs,
                    out,
                    client,
                    **paths,
                    config=config,
                    dask_options=options,
                    step=_stage_progress(progress),
                )
        else:
            status = console.status("extracting following events") if not quiet else nullcontext()
            with status:
                result = run_extract(inputs, out, **paths, config=config)
    except AisFollowError as error:
        raise _fail(error) from None
    if not quiet:
        print_extract(result.counts, out)


@app.command("fit-reward")
def fit_reward_command(
    events: Annotated[list[Path], typer.Argument(help="Event samples from `extract`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Reward config, TOML.")],
    plot: Annotated[Path | None, typer.Option(help="Histogram with fits, PNG.")] = None,
    t_max: Annotated[float, typer.Option(help="Upper end of the fitted range, s.")] = 1000.0,
    per: Annotated[str, typer.Option(help="Fit every `sample` or one value per `event`.")] = (
        "sample"
    ),
    by: Annotated[
        list[str] | None, typer.Option(help="Also fit per `direction` and/or `length` class.")
    ] = None,
    bootstrap: Annotated[int, typer.Option(help="Bootstrap replicates (0: none).")] = 1000,
    beta: Annotated[float, typer.Option(help="Comfort weight of the reward.")] = 0.0004,
    truncated: Annotated[
        bool, typer.Option(help="Write the truncation-aware fit instead of the plain one.")
    ] = False,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No tables.")] = False,
) -> None:
    """Fit a lognormal to the bow-stern time gap and write the reward configuration.

    The plain fit on (0, t_max] is the study's; the truncation-aware fit, bootstrap intervals
    (resampling whole events), KS statistic and AIC against gamma and Weibull are reported
    beside it.

    **Example**

        aisfollow fit-reward events.parquet --out reward.toml --plot timegap.png --by direction
    """
    try:
        options = FitOptions(
            t_max_s=t_max,
            per=per,
            by=tuple(by or ()),
            n_boot=bootstrap,
            beta=beta,
            truncated=truncated,
            seed=seed,
        )
        status = console.status("fitting the time-gap distribution") if not quiet else nullcontext()
        with status:
            content = fit_reward(events, out, plot=plot, options=options)
    except AisFollowError as error:
        raise _fail(error) from None
    if not quiet:
        print_fit(content["time_gap"], out)


def print_fit(block: dict, out: Path) -> None:
    """Print the fitted parameters and goodness of fit (to standard error)."""
    table = Table(title=f"Time-gap fit on (0, {block['t_max_s']:g}] s")
    for column in ("fit", "mu", "sigma", "mode (s)", "samples", "events"):
        table.add_column(column, justify="right")
    for name in ("plain", "truncated"):
        fit = block[name]
        mode = math.exp(fit["mu"] - fit["sigma"] ** 2)
        style = "bold" if block["fit"] == name else None
        table.add_row(
            name,
            f"{fit['mu']:.3f}",
            f"{fit['sigma']:.3f}",
            f"{mode:.0f}",
            f"{block['n_samples']:,}",
            f"{block['n_events']:,}",
            style=style,
        )
    console.print(table)
    if "ci95" in block:
        ci = block["ci95"]
        console.print(
            f"95 % CI (events resampled): mu {ci['mu'][0]:.3f} .. {ci['mu'][1]:.3f}, "
            f"sigma {ci['sigma'][0]:.3f} .. {ci['sigma'][1]:.3f}"
        )
        if "warning" in ci:
            console.print(f"[yellow]warning:[/] {ci['warning']}")
    gof = block["goodness_of_fit"]
    console.print(
        f"KS {gof['ks_statistic']:.3f}; AIC lognormal {gof['aic_lognormal']:.0f}, "
        f"gamma {gof['aic_gamma']:.0f}, Weibull {gof['aic_weibull']:.0f}; "
        f"{block['n_cut_above_t_max']:,} samples above t_max left out"
    )
    console.print(f"reward config written to {out}")


@app.command("synth")
def synth_command(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
    hours: Annotated[float, typer.Option(help="Recorded span, h.")] = 24.0,
    seed: Annotated[int, typer.Option(help="Seed (the data are deterministic for it).")] = 0,
    vessels_per_day: Annotated[float, typer.Option(help="Mean vessels entering per day.")] = 250.0,
    mu: Annotated[float, typer.Option(help="Mean of ln(desired time gap / s).")] = 5.41,
    sigma: Annotated[float, typer.Option(help="Std of ln(desired time gap / s).")] = 1.06,
    fmt: Annotated[
        str, typer.Option("--format", help="AIS files to write: parquet,csv,nmea.")
    ] = "parquet",
    axis: Annotated[Path, typer.Option(help="River axis.")] = DEFAULT_AXIS,
    profile: Annotated[Path, typer.Option(help="River profile.")] = DEFAULT_PROFILE,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress or summary.")] = False,
) -> None:
    """Generate synthetic Middle Rhine AIS with known following behaviour, and its truth.

    Writes `ais.parquet` / `ais.csv` (DMA layout) / `ais.nmea`, `truth.parquet`,
    `vessels.parquet` and `synth.json` to `--out`.

    **Example**

        aisfollow synth --out synthetic/day --hours 24 --seed 1 --format parquet,nmea
    """
    try:
        config = SynthConfig(
            traffic=TrafficConfig(
                hours=hours, seed=seed, vessels_per_day=vessels_per_day, mu=mu, sigma=sigma
            ),
            formats=tuple(f.strip() for f in fmt.split(",") if f.strip()),
        )
        river_axis, river_profile = load_axis(axis), load_profile(profile)
        with _progress(quiet) as progress:
            task = progress.add_task("synthesising", total=1.0)

            def advance(stage: str, fraction: float) -> None:
                progress.update(task, completed=fraction, description=stage)

            summary = synthesise(out, river_axis, river_profile, config, progress=advance)
    except AisFollowError as error:
        raise _fail(error) from None
    if not quiet:
        console.print(
            f"{summary['vessels']} vessels, {summary['reports']:,} AIS reports, "
            f"{summary['true_following_samples']:,} true following samples (10 s) written to {out}"
        )


@app.command("train")
def train_command(
    out: Annotated[Path, typer.Option("--out", "-o", help="Run folder.")] = Path("runs/paper"),
    reward: Annotated[Path | None, typer.Option(help="reward.toml from fit-reward.")] = None,
    config: Annotated[
        Path | None, typer.Option(help="Training config TOML (default: configs/paper.toml values).")
    ] = None,
    steps: Annotated[int | None, typer.Option(help="Override [run] total_steps.")] = None,
    seeds: Annotated[str, typer.Option(help="Comma-separated seeds, run in parallel.")] = "0",
    resume: Annotated[bool, typer.Option(help="Continue from the newest checkpoint.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Train a DDPG vessel-following policy (stable-baselines3) on the training environment.

    The study's settings are the default. Every evaluation on held-back episodes is logged to
    `progress.csv`; the best policy (fewest collisions and groundings, then return) is kept as
    `policy.safetensors` + `policy.json`.

    **Example**

        aisfollow train --reward out/demo/reward.toml --steps 100000 --seeds 0,1 --out runs/paper
    """
    from ais_follow.reward.function import load_reward_config
    from ais_follow.rl.job import load_train_config, train

    try:
        reward_config = load_reward_config(reward) if reward else None
        train_config = load_train_config(config, reward_config)
        if steps is not None:
            train_config = replace(train_config, run=replace(train_config.run, total_steps=steps))
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
        total = train_config.run.total_steps
        with Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=console,
            disable=quiet or len(seed_list) > 1,
            transient=True,
        ) as progress:
            task = progress.add_task("training", total=total)

            def advance(step: int, latest: dict | None) -> None:
                text = "training"
                if latest:
                    text = (
                        f"training | eval: return {latest['mean_return']:.2f}, "
                        f"collisions {latest['collisions']}, groundings {latest['groundings']}"
                    )
                progress.update(task, completed=step, description=text)

            results = train(train_config, out, seed_list, resume=resume, progress=advance)
    except (AisFollowError, ValueError) as error:
        raise _fail(error) from None
    if not quiet:
        for r in results:
            best = r["best"] or {}
            console.print(
                f"seed {r['seed']}: {r['steps']:,} steps in {r['wall_s']:.0f} s "
                f"({r['steps_per_s']:.0f} steps/s); best at {best.get('step')}: "
                f"{best.get('collisions')} collisions, {best.get('groundings')} groundings, "
                f"return {best.get('mean_return', float('nan')):.3f}"
            )


SHIPPED_POLICY = Path(__file__).resolve().parents[1] / "models" / "ddpg_paper"
SAMPLE_EVENTS = Path(__file__).resolve().parents[1] / "sample_data" / "synthetic" / "events.parquet"


@app.command("export-onnx")
def export_onnx_command(
    policy: Annotated[Path, typer.Argument(help="Policy folder (policy.json + .safetensors).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="ONNX file to write.")],
) -> None:
    """Export a trained actor as ONNX: normalised observation (n, 7) to P / P_max (n, 1).

    Needs the `onnx` extra (`pip install 'aisfollow[onnx]'`). See docs/train.md.

    **Example**

        aisfollow export-onnx models/ddpg_paper --out ddpg_paper.onnx
    """
    from ais_follow.rl.policy import export_onnx, load_policy

    try:
        export_onnx(load_policy(policy), out)
    except AisFollowError as error:
        raise _fail(error) from None
    console.print(f"actor written to {out}")


@app.command("validate")
def validate_command(
    out: Annotated[Path, typer.Option("--out", "-o", help="Report folder.")],
    policy: Annotated[
        Path | None, typer.Option(help="Policy folder (default: the shipped models/ddpg_paper).")
    ] = None,
    scenarios: Annotated[
        str, typer.Option(help="all, or some of ar1,sine,rhine,platoon,replay.")
    ] = "all",
    controllers: Annotated[str, typer.Option(help="rl and/or idm.")] = "rl,idm",
    reward: Annotated[
        Path | None, typer.Option(help="reward.toml (time-gap metrics, IDM).")
    ] = None,
    profile: Annotated[
        Path, typer.Option(help="River profile of the Rhine scenarios.")
    ] = DEFAULT_PROFILE,
    events: Annotated[
        Path, typer.Option(help="Events file (`extract` samples) of the replay scenario.")
    ] = SAMPLE_EVENTS,
    replay_event: Annotated[
        int | None, typer.Option(help="Event to replay (default: the longest).")
    ] = None,
    episodes: Annotated[int, typer.Option(help="Monte-Carlo AR(1) episodes.")] = 500,
    seed: Annotated[int, typer.Option(help="Seed of the AR(1) episodes.")] = 2_000_000,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No tables.")] = False,
) -> None:
    """Run the study's validation scenarios with the RL policy and the IDM baseline.

    Writes `metrics.csv`/`.parquet`, the time series of every run, a figure per scenario and
    `summary.md` to `--out`.

    **Example**

        aisfollow validate --policy runs/paper --scenarios all --out reports/paper
    """
    from ais_follow.reward.function import load_reward_config
    from ais_follow.rl.job import load_run_env
    from ais_follow.rl.policy import load_policy
    from ais_follow.sim.simulator import EnvConfig
    from ais_follow.validation.controllers import IDMController, IDMParams, RLController
    from ais_follow.validation.job import SCENARIOS, validate
    from ais_follow.validation.scenarios import load_recorded_pair

    try:
        names = [c.strip() for c in controllers.split(",") if c.strip()]
        folder = policy or SHIPPED_POLICY
        if "rl" in names and not (folder / "policy.json").exists():
            raise ConfigError(
                f"{folder}: no policy.json; train one with `aisfollow train` and pass "
                "--policy RUN_FOLDER, or use --controllers idm"
            )
        # the policy's own training environment where it has one, else the study's
        trained_env = load_run_env(folder) if "rl" in names else None
        config = trained_env or EnvConfig()
        reward_config = load_reward_config(reward) if reward else config.reward
        config = replace(config, reward=reward_config)
        chosen = []
        if "rl" in names:
            chosen.append(RLController(load_policy(folder), config))
        if "idm" in names:
            chosen.append(IDMController(config.vessel, IDMParams(time_gap_s=reward_config.mode_s)))
        if not chosen:
            raise ConfigError(f"--controllers {controllers!r}: expected rl and/or idm")
        wanted = SCENARIOS if scenarios == "all" else tuple(s.strip() for s in scenarios.split(","))
        pair = load_recorded_pair(events, replay_event) if "replay" in wanted else None
        status = console.status("running validation scenarios") if not quiet else nullcontext()
        with status:
            metrics = validate(
                chosen,
                out,
                config=config,
                profile=load_profile(profile),
                scenarios=wanted,
                episodes=episodes,
                seed=seed,
                replay=pair,
            )
    except AisFollowError as error:
        raise _fail(error) from None
    if not quiet:
        console.print((out / "summary.md").read_text(), markup=False)
        console.print(f"{len(metrics)} metric rows written to {out}")


if __name__ == "__main__":  # pragma: no cover
    app()
