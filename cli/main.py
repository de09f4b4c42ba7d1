"""``aisfollow``: the command line. Each command parses options and calls the library.

Startup stays light: the heavy libraries (pandas, pyarrow, scipy, torch, dask) are imported
inside the commands that use them, and the option defaults are read from the stages' config
dataclasses, which import none of them.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.text import Text

from ais_follow import __version__
from ais_follow.configs import load_config
from ais_follow.errors import AisFollowError, AisFollowWarning, ConfigError
from ais_follow.events.config import ExtractConfig
from ais_follow.ingest.config import CleaningConfig, IngestOptions
from ais_follow.resources import (
    SAMPLE_AXIS,
    SAMPLE_EVENTS,
    SAMPLE_PROFILE,
    SHIPPED_POLICY,
    bundled,
)
from ais_follow.reward.config import FitOptions
from ais_follow.scale.config import DaskOptions
from ais_follow.synth.config import FORMATS as SYNTH_FORMATS
from ais_follow.synth.config import SynthConfig, TrafficConfig
from ais_follow.validation.config import (
    CONTROLLERS,
    POLICY_CONTROLLERS,
    SCENARIOS,
    ChanceConfig,
    SelectionConfig,
    ValidateConfig,
)

if TYPE_CHECKING:
    from rich.progress import Progress

    from ais_follow.events.core import ExtractCounts
    from ais_follow.ingest.job import IngestReport
    from ais_follow.river.profile import RiverProfile

INPUT_FORMATS = ("auto", "nmea", "dma", "marinecadastre", "csv", "parquet")
"""``ingest --format`` choices (checked against the readers' own list when the command runs)."""


def _flag_without_type(option: Any, ctx: Any) -> str | None:
    """Typer 0.2x labels boolean flags ``<bool>`` as if they took a value; show nothing."""
    if getattr(option, "is_flag", False) and option.metavar is None:
        return None
    return _typer_display_type(option, ctx)


try:  # a display-only fix; if typer's internals move, help keeps typer's own labels
    from typer.core import TyperOption

    _typer_display_type = TyperOption.display_type_rich
    TyperOption.display_type_rich = _flag_without_type  # type: ignore[method-assign]
except (ImportError, AttributeError):  # pragma: no cover
    pass

app = typer.Typer(
    name="aisfollow",
    help="From inland AIS tracks to a calibrated, trained and validated vessel-following "
    "controller.",
    no_args_is_help=True,
    rich_markup_mode="markdown",
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)


def _say(message: str | Text) -> None:
    """Print a message as plain text, never read as markup and never broken across lines.

    A path in it can be copied whole, and a Markdown table keeps its rows.
    """
    console.print(message, markup=False, soft_wrap=True)


def _fail(error: Exception) -> typer.Exit:
    """Print an error as plain text (data are never read as markup) and exit with code 2."""
    _say(Text.assemble(("error: ", "bold red"), str(error)))
    return typer.Exit(code=2)


def _show_warning(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
    if issubclass(category, AisFollowWarning):
        _say(Text.assemble(("warning: ", "bold yellow"), str(message)))
    else:  # pragma: no cover - library warnings keep Python's format
        filename, lineno = args[:2]
        text = warnings.formatwarning(message, category, filename, lineno, kwargs.get("line"))
        console.print(Text(text.strip()))


warnings.showwarning = _show_warning


def _given(ctx: typer.Context, **fields: str) -> dict[str, Any]:
    """The options given on the command line, by config field (``field="option_name"``).

    Options left at their default do not override a ``--config`` file.
    """
    given = ("COMMANDLINE", "ENVIRONMENT")  # by name: typer may carry its own click

    def source(name: str) -> str:
        found = ctx.get_parameter_source(name)
        return found.name if found is not None else "DEFAULT"

    return {field: ctx.params[name] for field, name in fields.items() if source(name) in given}


def _parse_time(text: str | None, option: str) -> datetime | None:
    """An ISO 8601 time as an aware UTC datetime (UTC where no offset is given)."""
    if text is None:
        return None
    try:
        stamp = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise typer.BadParameter(f"not an ISO 8601 time: {text!r}", param_hint=option) from exc
    return stamp.replace(tzinfo=UTC) if stamp.tzinfo is None else stamp.astimezone(UTC)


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


def _names(text: str | None) -> tuple[str, ...] | None:
    """A comma-separated list (``None`` stays ``None``: not given)."""
    if text is None:
        return None
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _progress(quiet: bool) -> Progress:
    """A transient progress bar on standard error (silent with ``--quiet``)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=console,
        disable=quiet,
        transient=True,
    )


def _status(text: str, quiet: bool) -> Any:
    return console.status(text) if not quiet else nullcontext()


@contextmanager
def _errors() -> Iterator[None]:
    """Turn the library's input errors into a clear message and exit code 2."""
    try:
        yield
    except AisFollowError as error:
        raise _fail(error) from None


ENGINES = ("pandas", "dask")

Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or tables.")]
EngineOption = Annotated[
    str,
    typer.Option(
        help="`pandas` (in memory, one process) or `dask` (a local or remote Dask cluster).",
        metavar="ENGINE",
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
KmFallsOption = Annotated[
    bool,
    typer.Option(
        "--km-falls-downstream",
        help="The --profile's kilometres fall downstream (the Danube); default: they grow "
        "(the Rhine).",
    ),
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
    tasks: dict[str, Any] = {}

    def step(stage: str, done: int, total: int) -> None:
        if stage not in tasks:
            tasks[stage] = progress.add_task(stage, total=max(total, 1))
        progress.update(tasks[stage], completed=done)

    return step


def _version(value: bool) -> None:
    if value:
        typer.echo(f"aisfollow {__version__}")
        raise typer.Exit()


_DEBUG = {"on": bool(os.environ.get("AISFOLLOW_DEBUG"))}
"""Whether an unexpected error shows its traceback (``--debug`` or ``AISFOLLOW_DEBUG=1``)."""


@app.callback()
def main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print version."),
    ] = False,
    debug: Annotated[
        bool, typer.Option("--debug", help="Show the traceback of an unexpected error.")
    ] = False,
) -> None:
    """From inland AIS tracks to a calibrated, trained and validated vessel-following controller.

    **Example**

        aisfollow ingest day.nmea --out tracks.parquet --report cleaning.json

        aisfollow COMMAND --help
    """
    if debug:
        _DEBUG["on"] = True


def run(args: list[str] | None = None) -> None:
    """The ``aisfollow`` entry point: the app, with every failure as one clear line.

    An :class:`~ais_follow.errors.AisFollowError` (bad input) exits with code 2; a file
    system error names the file and exits with 2; anything unexpected prints its type and
    message and exits with 1, with the traceback under ``--debug``.
    """
    try:
        app(args=args, prog_name="aisfollow")
    except AisFollowError as error:
        raise SystemExit(_fail(error).exit_code) from None
    except OSError as error:
        if _DEBUG["on"]:
            raise
        where = f"{error.filename}: " if error.filename else ""
        console.print(
            Text.assemble(("error: ", "bold red"), f"{where}{error.strerror or error}"),
            soft_wrap=True,
        )
        raise SystemExit(2) from None
    except Exception as error:
        if _DEBUG["on"]:
            raise
        console.print(
            Text.assemble(
                ("error: ", "bold red"),
                f"unexpected {type(error).__name__}: {error} (run again with --debug for the "
                "traceback, and please report it)",
            ),
            soft_wrap=True,
        )
        raise SystemExit(1) from None


def print_report(report: IngestReport) -> None:
    """Print the cleaning report as tables (to standard error)."""
    from rich.table import Table

    table = Table(title="Cleaning report", show_lines=False)
    table.add_column("what")
    table.add_column("reason")
    table.add_column("rows", justify="right")
    table.add_row("rows in", "", f"{report.rows_in:,}")
    for reason, count in report.dropped.items():
        table.add_row("dropped", Text(reason), f"{count:,}")
    table.add_row("rows out", "", f"{report.rows_out:,}", style="bold")
    for reason, count in report.altered.items():
        table.add_row("altered", Text(reason), f"{count:,}", style="dim")
    for problem, count in report.bad_lines["by_problem"].items():
        table.add_row("bad lines", Text(problem), f"{count:,}", style="yellow")
    console.print(table)
    _say(f"{report.rows_out:,} rows of {report.vessels_out:,} vessels written to {report.output}")


@app.command("ingest")
def ingest_command(
    inputs: Annotated[
        list[Path],
        typer.Argument(
            help="AIS files or folders (NMEA, DMA, MarineCadastre, CSV, Parquet; text formats "
            "may be gzip, bzip2, xz or zstd compressed, or a ZIP archive of one file)."
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output tracks, Parquet.")],
    report: Annotated[
        Path | None, typer.Option("--report", help="Write the cleaning report as JSON here.")
    ] = None,
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            metavar="FORMAT",
            help=f"Input format, one of: {', '.join(INPUT_FORMATS)}.",
        ),
    ] = "auto",
    columns: Annotated[
        Path | None,
        typer.Option(
            "--columns",
            help="Column map (TOML) for CSV or Parquet input whose columns are not recognised "
            "by name (docs/ingest.md).",
        ),
    ] = None,
    time_format: Annotated[
        str | None,
        typer.Option(
            "--time-format",
            help="Format of CSV and Parquet text times, a strptime format such as "
            "'%d/%m/%Y %H:%M:%S', or iso, epoch_s, epoch_ms, epoch_us, epoch_ns; replaces "
            "a column map's or preset's (default: ISO 8601 and day-first dotted dates).",
        ),
    ] = None,
    static: Annotated[
        list[Path] | None,
        typer.Option(
            "--static",
            help="Static table (CSV/Parquet: vessel id, dimensions, draught, type) joined to "
            "the positions by vessel id; repeatable.",
        ),
    ] = None,
    static_columns: Annotated[
        Path | None,
        typer.Option("--static-columns", help="Column map (TOML) for the --static tables."),
    ] = None,
    geo: Annotated[
        bool, typer.Option("--geo", help="Write the tracks as GeoParquet (point geometry).")
    ] = False,
    start: Annotated[str | None, typer.Option(help="Keep reports at or after (ISO, UTC).")] = None,
    end: Annotated[str | None, typer.Option(help="Keep reports before (ISO, UTC).")] = None,
    bbox: Annotated[str | None, typer.Option(help="Keep reports inside W,S,E,N (deg).")] = None,
    assume_time: Annotated[
        str | None,
        typer.Option(help="Time for NMEA records with no time information (ISO, UTC)."),
    ] = None,
    max_speed: Annotated[
        float,
        typer.Option(help="Implied speed (m/s) above which a report is a jump."),
    ] = CleaningConfig.max_speed_ms,
    max_bad_fraction: Annotated[
        float, typer.Option(help="Share of bad lines above which a file is an error.")
    ] = IngestOptions.max_bad_fraction,
    engine: EngineOption = "pandas",
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    quiet: Quiet = False,
) -> None:
    """Read AIS files, clean them, and write canonical tracks plus a cleaning report.

    Every dropped or altered row is counted by reason in the report. With `--engine dask`
    the files are read in parallel on a Dask cluster and `--out` is a folder of Parquet
    parts (one per vessel bucket) with the same rows. See docs/ingest.md.

    **Example**

        aisfollow ingest day.nmea dma_2024-05-01.csv --out tracks.parquet --report cleaning.json

        aisfollow ingest aisdk-2024-05-01.zip --out tracks.parquet

        aisfollow ingest positions.csv --static vessels.csv --out tracks.parquet --geo

        aisfollow ingest us_export.csv --time-format "%m/%d/%Y %I:%M:%S %p" --out tracks.parquet

        aisfollow ingest archive/2024-05/ --out tracks_2024-05 --engine dask --workers 2
    """
    _check_engine(engine, workers, scheduler)
    from ais_follow.ingest.job import expand_inputs, ingest
    from ais_follow.ingest.readers import FORMATS, load_column_map

    if fmt not in FORMATS:
        raise typer.BadParameter(
            f"{fmt!r}; expected one of {', '.join(FORMATS)}", param_hint="--format"
        )
    with _errors():
        files = expand_inputs(inputs)
        options = IngestOptions(
            format=fmt,
            column_map=load_column_map(columns) if columns else None,
            static_files=tuple(static or ()),
            static_column_map=(
                load_column_map(static_columns, kind="static") if static_columns else None
            ),
            geo=geo,
            assume_time=_parse_time(assume_time, "--assume-time"),
            cleaning=CleaningConfig(
                max_speed_ms=max_speed,
                start=_parse_time(start, "--start"),
                end=_parse_time(end, "--end"),
                bbox=_parse_bbox(bbox),
            ),
            max_bad_fraction=max_bad_fraction,
            time_format=time_format,
        )
        if engine == "dask":
            from ais_follow.scale.dask_engine import dask_client, ingest_dask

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
                        description=escape(f"reading {files[file_index].name}"),
                    )

                result = ingest(files, out, report_path=report, options=options, progress=advance)
    if not quiet:
        print_report(result)


def print_extract(counts: ExtractCounts, out: Path) -> None:
    """Print the extraction counts as a table (to standard error)."""
    from rich.table import Table

    table = Table(title="Following-event extraction")
    table.add_column("what")
    table.add_column("reason")
    table.add_column("count", justify="right")
    table.add_row("reports in", "", f"{counts.reports_in:,}")
    for reason, count in counts.reports_dropped.items():
        if count:
            table.add_row("reports not gridded", Text(reason), f"{count:,}", style="dim")
    table.add_row("grid samples", "", f"{counts.grid_samples:,}")
    for reason, count in counts.dropped.items():
        if count:
            table.add_row("not following", Text(reason), f"{count:,}", style="dim")
    for reason, count in counts.flagged.items():
        if count:
            table.add_row("flagged", Text(reason), f"{count:,}", style="yellow")
    table.add_row("following samples", "", f"{counts.following_samples:,}", style="bold")
    table.add_row("events", "", f"{counts.events:,}", style="bold")
    if counts.skipped_grid_steps:
        table.add_row("grid steps skipped (vessel absent)", "", f"{counts.skipped_grid_steps:,}")
    console.print(table)
    _say(f"samples written to {out}")


@app.command("extract")
def extract_command(
    ctx: typer.Context,
    inputs: Annotated[
        list[Path], typer.Argument(help="tracks.parquet from `ingest`, or raw AIS files.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Samples (Parquet, or .csv).")],
    config: Annotated[
        Path | None,
        typer.Option(help="Extraction settings (TOML, ExtractConfig's keys); options override."),
    ] = None,
    axis: Annotated[
        Path | None,
        typer.Option(
            help="River axis (GeoJSON, GPKG, SHP). Default: the bundled Middle Rhine sample."
        ),
    ] = None,
    profile: Annotated[
        Path | None,
        typer.Option(
            help="River profile (CSV, Parquet), or `flat` for no stream. Default: the bundled "
            "Middle Rhine sample, only with the bundled axis."
        ),
    ] = None,
    summary: Annotated[
        Path | None, typer.Option(help="Per-event summary (.csv or Parquet).")
    ] = None,
    report: Annotated[Path | None, typer.Option(help="Counts by reason, JSON.")] = None,
    from_km: Annotated[float | None, typer.Option(help="Keep followers from this km.")] = None,
    to_km: Annotated[float | None, typer.Option(help="Keep followers up to this km.")] = None,
    start: Annotated[str | None, typer.Option(help="Keep samples at or after (ISO).")] = None,
    end: Annotated[str | None, typer.Option(help="Keep samples before (ISO).")] = None,
    grid: Annotated[float, typer.Option(help="Time grid step, s.")] = ExtractConfig.grid_s,
    max_interp_gap: Annotated[
        float,
        typer.Option(
            help="Largest report gap across which a vessel is measured, s (a longer one is a "
            "long report gap; for sparse input see docs/extract.md)."
        ),
    ] = ExtractConfig.max_interp_gap_s,
    max_obstacle_gap: Annotated[
        float,
        typer.Option(
            help="Largest long report gap across which a vessel is still placed as an "
            "obstacle of the leader search, s (0: none)."
        ),
    ] = ExtractConfig.max_obstacle_gap_s,
    event_bridge: Annotated[
        float,
        typer.Option(help="Longest dropout inside one following event, s (hysteresis)."),
    ] = ExtractConfig.event_bridge_s,
    uncertain_leaders: Annotated[
        str,
        typer.Option(
            help="Samples behind a leader in a report gap or with an assumed hull: `keep` "
            "(flagged) or `drop` (counted).",
            metavar="keep|drop",
        ),
    ] = ExtractConfig.uncertain_leaders,
    max_speed_diff: Annotated[
        float, typer.Option(help="Largest follower-leader speed difference, m/s.")
    ] = ExtractConfig.max_speed_diff_ms,
    max_gap: Annotated[
        float, typer.Option(help="Largest bow-to-stern gap, m.")
    ] = ExtractConfig.max_gap_m,
    engine: EngineOption = "pandas",
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    partition_hours: Annotated[
        float,
        typer.Option(
            help="Length of the time windows extraction works in, h (both engines: memory "
            "follows it, results do not)."
        ),
    ] = DaskOptions.partition_hours,
    quiet: Quiet = False,
) -> None:
    r"""Detect vessel-following events and their gaps and time gaps.

    A follower follows a leader when both travel the same way, their hulls overlap
    laterally and their speeds differ by less than `--max-speed-diff`. Every grid sample
    that is not a following sample is counted by reason in `--report`. All of
    ExtractConfig's settings can be given in `--config` (see docs/extract.md).

    **Example**

        aisfollow extract tracks.parquet --out events.parquet --summary events.csv \
            --from-km 528 --to-km 588

        aisfollow extract tracks_2024-05/ --out events.parquet --engine dask --workers 2
    """
    _check_engine(engine, workers, scheduler)
    with _errors():
        given = _given(
            ctx,
            grid_s="grid",
            max_interp_gap_s="max_interp_gap",
            max_obstacle_gap_s="max_obstacle_gap",
            event_bridge_s="event_bridge",
            uncertain_leaders="uncertain_leaders",
            max_speed_diff_ms="max_speed_diff",
            max_gap_m="max_gap",
            from_km="from_km",
            to_km="to_km",
            start="start",
            end="end",
        )
        for key in ("start", "end"):
            if key in given:
                given[key] = _parse_time(given[key], f"--{key}")
        settings = dataclasses.replace(load_config(ExtractConfig, config), **given)
        paths = {
            "axis_path": axis,
            "profile_path": profile,
            "summary_path": summary,
            "report_path": report,
        }
        if engine == "dask":
            from ais_follow.scale.dask_engine import dask_client, extract_dask

            options = DaskOptions(
                workers=workers, scheduler=scheduler, partition_hours=partition_hours
            )
            with _progress(quiet) as progress, dask_client(options) as client:
                result = extract_dask(
                    inputs,
                    out,
                    client,
                    **paths,
                    config=settings,
                    dask_options=options,
                    step=_stage_progress(progress),
                )
        else:
            from ais_follow.events.job import run_extract

            with _status("extracting following events", quiet):
                result = run_extract(
                    inputs, out, **paths, config=settings, window_hours=partition_hours
                )
    if not quiet:
        print_extract(result.counts, out)


@app.command("fit-reward")
def fit_reward_command(
    ctx: typer.Context,
    events: Annotated[list[Path], typer.Argument(help="Event samples from `extract`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Time-gap calibration, TOML.")],
    config: Annotated[
        Path | None,
        typer.Option(help="Fit settings (TOML, FitOptions' keys); options override."),
    ] = None,
    plot: Annotated[Path | None, typer.Option(help="Histogram with fits, PNG.")] = None,
    t_max: Annotated[
        float, typer.Option(help="Upper end of the fitted range, s.")
    ] = FitOptions.t_max_s,
    per: Annotated[
        str, typer.Option(help="Fit every `sample` or one value per `event`.", metavar="PER")
    ] = FitOptions.per,
    by: Annotated[
        list[str] | None,
        typer.Option(help="Also fit per `direction` and/or `length` class (repeatable)."),
    ] = None,
    bootstrap: Annotated[int, typer.Option(help="Bootstrap replicates (0: none).")] = (
        FitOptions.n_boot
    ),
    fit: Annotated[
        str,
        typer.Option(
            help="The fit written as the law: `cap_aware` (each sample cut at min(t_max, "
            "max_gap / v)), `truncated` (at t_max) or `plain` (the study's).",
            metavar="FIT",
        ),
    ] = FitOptions.fit,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = FitOptions.seed,
    quiet: Quiet = False,
) -> None:
    """Fit a lognormal to the bow-stern time gap and write the time-gap calibration.

    The law written is the cap-aware fit: a lognormal truncated at each sample's own bound
    min(t_max, max_gap / v), because extraction keeps only gaps up to max_gap; the plain fit
    on (0, t_max] (the study's) and the one truncated at t_max only, bootstrap intervals
    (resampling whole following episodes), KS statistic and AIC against gamma and Weibull
    are reported beside it. The output holds the law (mu, sigma, t_max_s) and its
    provenance; the comfort weight beta is a training choice, set in the training config.
    See docs/fit-reward.md.

    **Example**

        aisfollow fit-reward events.parquet --out reward.toml --plot timegap.png --by direction
    """
    with _errors():
        base = load_config(FitOptions, config)
        given = _given(
            ctx,
            t_max_s="t_max",
            per="per",
            by="by",
            n_boot="bootstrap",
            fit="fit",
            seed="seed",
        )
        if "by" in given:
            given["by"] = tuple(given["by"])
        options = dataclasses.replace(base, **given)
        from ais_follow.reward.job import fit_reward

        with _status("fitting the time-gap distribution", quiet):
            content = fit_reward(events, out, plot=plot, options=options)
    if not quiet:
        print_fit(content["time_gap"], out)


def print_fit(block: dict, out: Path) -> None:
    """Print the fitted parameters and goodness of fit (to standard error)."""
    import math

    from rich.table import Table

    table = Table(title=Text(f"Time-gap fit on (0, {block['t_max_s']:g}] s"))
    for column in ("fit", "mu", "sigma", "mode (s)", "samples", "events"):
        table.add_column(column, justify="right")
    for name in ("cap_aware", "truncated", "plain"):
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
        _say(
            f"95 % CI (events resampled): mu {ci['mu'][0]:.3f} .. {ci['mu'][1]:.3f}, "
            f"sigma {ci['sigma'][0]:.3f} .. {ci['sigma'][1]:.3f}"
        )
        if "warning" in ci:
            _say(Text.assemble(("warning: ", "yellow"), str(ci["warning"])))
    gof = block["goodness_of_fit"]
    _say(
        f"KS {gof['ks_statistic']:.3f}; AIC lognormal {gof['aic_lognormal']:.0f}, "
        f"gamma {gof['aic_gamma']:.0f}, Weibull {gof['aic_weibull']:.0f}; "
        f"{block['n_cut_above_t_max']:,} samples above t_max left out"
    )
    _say(f"time-gap calibration written to {out}")


@app.command("synth")
def synth_command(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
    config: Annotated[
        Path | None,
        typer.Option(
            help="Settings (TOML: SynthConfig's keys, with [traffic] and [realism] tables, "
            "e.g. realism.no_dimensions_share); options override."
        ),
    ] = None,
    hours: Annotated[float, typer.Option(help="Recorded span, h.")] = TrafficConfig.hours,
    seed: Annotated[
        int, typer.Option(help="Seed (the data are deterministic for it).")
    ] = TrafficConfig.seed,
    vessels_per_day: Annotated[
        float, typer.Option(help="Mean vessels entering per day.")
    ] = TrafficConfig.vessels_per_day,
    mu: Annotated[float, typer.Option(help="Mean of ln(desired time gap / s).")] = TrafficConfig.mu,
    sigma: Annotated[
        float, typer.Option(help="Std of ln(desired time gap / s).")
    ] = TrafficConfig.sigma,
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            metavar="FORMATS",
            help=f"AIS files to write, comma-separated, some of: {', '.join(SYNTH_FORMATS)}.",
        ),
    ] = ",".join(SynthConfig().formats),
    axis: Annotated[
        Path | None, typer.Option(help="River axis. Default: the bundled Middle Rhine sample.")
    ] = None,
    profile: Annotated[
        Path | None, typer.Option(help="River profile. Default: the bundled Middle Rhine sample.")
    ] = None,
    quiet: Quiet = False,
) -> None:
    """Generate synthetic Middle Rhine AIS with known following behaviour, and its truth.

    Writes `ais.parquet` / `ais.csv` (DMA layout) / `ais.nmea`, `truth.parquet`,
    `vessels.parquet` and `synth.json` to `--out`. See docs/synth.md.

    **Example**

        aisfollow synth --out synthetic/day --hours 24 --seed 1 --format parquet,nmea
    """
    with _errors():
        from ais_follow.river.axis import load_axis
        from ais_follow.river.profile import load_profile
        from ais_follow.synth.job import synthesise

        base = load_config(SynthConfig, config)
        traffic = _given(
            ctx,
            hours="hours",
            seed="seed",
            vessels_per_day="vessels_per_day",
            mu="mu",
            sigma="sigma",
        )
        formats = _given(ctx, formats="fmt")
        settings = dataclasses.replace(
            base,
            traffic=dataclasses.replace(base.traffic, **traffic),
            **{k: _names(v) or () for k, v in formats.items()},
        )
        river_axis = load_axis(axis or bundled(SAMPLE_AXIS))
        river_profile = load_profile(profile or bundled(SAMPLE_PROFILE))
        with _progress(quiet) as progress:
            task = progress.add_task("synthesising", total=1.0)

            def advance(stage: str, fraction: float) -> None:
                progress.update(task, completed=fraction, description=escape(stage))

            summary = synthesise(out, river_axis, river_profile, settings, progress=advance)
    if not quiet:
        _say(
            f"{summary['vessels']} vessels, {summary['reports']:,} AIS reports, "
            f"{summary['true_following_samples']:,} true following samples (10 s) written to {out}"
        )


def _train_config_path(config: Path | None) -> Path | None:
    """A config file, or the name of a bundled one (``paper``, ``safe_tgap``, ...)."""
    if config is None or config.exists():
        return config
    from ais_follow.resources import config_file

    named = config_file(config.stem) if config.suffix in ("", ".toml") else None
    if named is not None and named.exists() and config.parent in (Path("."), Path("configs")):
        return named
    return config


@app.command("train")
def train_command(
    out: Annotated[Path, typer.Option("--out", "-o", help="Run folder.")] = Path("runs/paper"),
    reward: Annotated[
        Path | None,
        typer.Option(help="reward.toml from fit-reward: replaces only the time-gap law."),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            help="Training config TOML, or a bundled one by name (paper, safe_tgap, ...). "
            "Default: the study's settings (configs/paper.toml).",
        ),
    ] = None,
    steps: Annotated[int | None, typer.Option(help="Override [run] total_steps.")] = None,
    seeds: Annotated[str, typer.Option(help="Comma-separated seeds, run in parallel.")] = "0",
    resume: Annotated[bool, typer.Option(help="Continue from the newest checkpoint.")] = False,
    backend: Annotated[
        str,
        typer.Option(
            help="sb3 (stable-baselines3, the reference) or jax (compiled; one process per "
            "core, its seeds taking turns; about 24x faster for one seed, 82x for 32).",
        ),
    ] = "sb3",
    quiet: Quiet = False,
) -> None:
    """Train a DDPG, TD3 or SAC vessel-following policy on the training environment.

    The study's settings are the default. `--reward` replaces mu, sigma and t_max_s of the
    config's `[env.reward]`; beta and the shaping stay the config's, and the run's
    `config.toml` records where each reward field came from (`[reward_sources]`). Every
    evaluation on held-back episodes is logged to `progress.csv`; the best policy (fewest
    collisions and groundings, then return) is kept as `policy.safetensors` + `policy.json`.
    `--backend jax` trains the same algorithm compiled in JAX (the `jax` extra), with the
    same run folders. See docs/train.md.

    **Example**

        aisfollow train --reward out/demo/reward.toml --config safe_tgap --seeds 0,1 --out runs/t

        aisfollow train --config safe_tgap --backend jax --seeds 0,1,2,3,4,5,6,7 --out runs/j
    """
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with _errors():
        from ais_follow.reward.config import load_time_gap_law
        from ais_follow.rl.config import load_train_config, reward_sources
        from ais_follow.rl.job import train

        path = _train_config_path(config)
        law = load_time_gap_law(reward) if reward else None
        train_config = load_train_config(path, law)
        if steps is not None:
            run = dataclasses.replace(train_config.run, total_steps=steps)
            train_config = dataclasses.replace(train_config, run=run)
        try:
            seed_list = [int(s) for s in seeds.split(",") if s.strip()]
        except ValueError as exc:
            raise ConfigError(f"--seeds {seeds!r}: expected comma-separated integers") from exc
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
                progress.update(task, completed=step, description=escape(text))

            results = train(
                train_config,
                out,
                seed_list,
                resume=resume,
                progress=advance,
                sources=reward_sources(path, law),
                backend=backend,
            )
    if not quiet:
        for r in results:
            best = r["best"] or {}
            _say(
                f"seed {r['seed']}: {r['steps']:,} steps in {r['wall_s']:.0f} s "
                f"({r['steps_per_s']:.0f} steps/s); best at {best.get('step')}: "
                f"{best.get('collisions')} collisions, {best.get('groundings')} groundings, "
                f"return {best.get('mean_return', float('nan')):.3f}"
            )


@app.command("export-onnx")
def export_onnx_command(
    policy: Annotated[Path, typer.Argument(help="Policy folder (policy.json + .safetensors).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="ONNX file to write.")],
) -> None:
    """Export a trained actor as ONNX: normalised observation (n, k) to P / P_max (n, 1).

    `k` is the policy's own input size, from its policy.json: 7 for the study's observations,
    10 for the shipped policy. A policy's power-rate bound and coast guard act on the power
    outside the graph: the model's doc string states them, and whoever runs it applies them.
    Needs the `onnx` extra (`pip install 'aisfollow[onnx]'`). See docs/export-onnx.md.

    **Example**

        aisfollow export-onnx models/ddpg_paper --out ddpg_paper.onnx
    """
    with _errors():
        from ais_follow.rl.policy import export_onnx, load_policy

        actor = load_policy(policy)
        export_onnx(actor, out)
    names = ", ".join(actor.observation.names) if actor.observation else ""
    _say(f"actor written to {out}: input (n, {actor.input_size}) [{names}], output (n, 1)")


@app.command("validate")
def validate_command(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option("--out", "-o", help="Report folder.")],
    policy: Annotated[
        Path | None,
        typer.Option(help=f"Policy folder. Default: the shipped {SHIPPED_POLICY}."),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(help="Validation settings (TOML, ValidateConfig's keys); options override."),
    ] = None,
    scenarios: Annotated[
        str, typer.Option(help=f"Comma-separated, some of: {', '.join(SCENARIOS)}; or all.")
    ] = "all",
    controllers: Annotated[
        str,
        typer.Option(
            help=f"Comma-separated, some of: {', '.join(CONTROLLERS)} (idm_bounded: the IDM under"
            " the policy's power-rate bound; guard: the policy's coast guard behind full power"
            " asked, what the guard does without the actor)."
        ),
    ] = ",".join(ValidateConfig.controllers),
    reward: Annotated[
        Path | None,
        typer.Option(help="reward.toml: the time-gap law of the metrics and the IDM."),
    ] = None,
    beta: Annotated[
        float | None,
        typer.Option(help="Comfort weight of the scoring reward. Default: the policy's own."),
    ] = None,
    profile: Annotated[
        Path | None,
        typer.Option(
            help="River profile of the Rhine scenarios. Default: the bundled Middle Rhine sample."
        ),
    ] = None,
    km_falls_downstream: KmFallsOption = False,
    events: Annotated[
        Path | None,
        typer.Option(
            help="Events file (`extract` samples) of the replay scenario. "
            "Default: the bundled synthetic day's events."
        ),
    ] = None,
    replay_event: Annotated[
        int | None, typer.Option(help="Event to replay. Default: the longest.")
    ] = None,
    episodes: Annotated[int, typer.Option(help="Monte-Carlo AR(1) episodes.")] = (
        ValidateConfig.episodes
    ),
    seed: Annotated[
        int, typer.Option(help="Seed of the AR(1) episodes and of the variant draws.")
    ] = ValidateConfig.seed,
    variants: Annotated[
        int,
        typer.Option(help="Also run this many drawn variants of each of sine, rhine, platoon."),
    ] = ValidateConfig.variants,
    safety_filter: Annotated[
        bool,
        typer.Option(
            "--safety-filter",
            help="Also run each controller behind the stopping-distance filter (NAME+filter).",
        ),
    ] = ValidateConfig.safety_filter,
    idm_time_gap: Annotated[
        float | None,
        typer.Option(
            help="The IDM baselines' time gap, s. Default: the mode of the scoring reward."
        ),
    ] = ValidateConfig.idm_time_gap_s,
    idm_speed: Annotated[
        float | None,
        typer.Option(
            help="The IDM baselines' desired speed through the water, m/s. Default: the"
            " IDM's own (docs/validate.md)."
        ),
    ] = ValidateConfig.idm_desired_speed_ms,
    quiet: Quiet = False,
) -> None:
    """Run the study's validation scenarios with the RL policy and the IDM baseline.

    Every policy runs in the same fixed world (the study's vessel and AR(1) processes, the
    depth below keel floored at 0.3 m), whatever it was trained on, and observes what its
    `policy.json` lists. Runs are scored with the policy's own training reward (`--reward`
    replaces its time-gap law, `--beta` its comfort weight) and with the study's reward
    (`mean_study_reward`). Writes `metrics.csv`/`.parquet`, the time series of every run, a
    figure per scenario and `summary.md` to `--out`; `--variants N` adds N drawn variants of
    sine, rhine and platoon (`variants.csv`, `variant_summary.csv`). See docs/validate.md.

    **Example**

        aisfollow validate --policy runs/paper --scenarios sine,platoon --out reports/paper

        aisfollow validate --variants 50 --seed 7 --safety-filter --out reports/variants
    """
    with _errors():
        given = _given(
            ctx,
            scenarios="scenarios",
            controllers="controllers",
            episodes="episodes",
            seed="seed",
            replay_event="replay_event",
            beta="beta",
            variants="variants",
            safety_filter="safety_filter",
            idm_time_gap_s="idm_time_gap",
            idm_desired_speed_ms="idm_speed",
            profile="profile",
            km_falls_downstream="km_falls_downstream",
            events="events",
        )
        for name in ("profile", "events"):  # recorded whole, so --config repeats from anywhere
            if name in given:
                given[name] = str(Path(given[name]).resolve())
        if "scenarios" in given:
            given["scenarios"] = SCENARIOS if scenarios == "all" else _names(scenarios)
        if "controllers" in given:
            given["controllers"] = _names(controllers)
        settings = dataclasses.replace(load_config(ValidateConfig, config), **given)
        from ais_follow.river.profile import load_profile

        river = load_profile(
            settings.profile or bundled(SAMPLE_PROFILE), not settings.km_falls_downstream
        )
        metrics = _validate(settings, out, policy, reward, river, quiet)
    if not quiet:
        _say((out / "summary.md").read_text())
        _say(f"{len(metrics)} metric rows written to {out}")


def _validate(
    settings: ValidateConfig,
    out: Path,
    policy: Path | None,
    reward: Path | None,
    river: RiverProfile,
    quiet: bool,
) -> Any:
    """Build the controllers and the scoring environment, then run :func:`validate`."""
    from ais_follow.reward.config import load_time_gap_law
    from ais_follow.rl.config import load_run_env
    from ais_follow.rl.policy import load_policy
    from ais_follow.sim.simulator import EnvConfig
    from ais_follow.validation.job import chosen_controllers, validate, write_settings
    from ais_follow.validation.scenarios import load_recorded_pair, validation_world

    folder = policy or bundled(SHIPPED_POLICY)
    with_policy = bool(set(POLICY_CONTROLLERS) & set(settings.controllers))
    if with_policy and not (folder / "policy.json").exists():
        raise ConfigError(
            f"{folder}: no policy.json; train one with `aisfollow train` and pass "
            "--policy RUN_FOLDER, or use --controllers idm"
        )
    # the world is fixed (validation_world); the policy's training config gives only the
    # reward it is scored with (its training reward), else the study's
    trained = (load_run_env(folder) if with_policy else None) or EnvConfig()
    scoring = trained.reward
    if reward is not None:
        scoring = load_time_gap_law(reward).apply(scoring)
    if settings.beta is not None:
        scoring = dataclasses.replace(scoring, beta=settings.beta)
    config = validation_world(scoring)
    actor = load_policy(folder) if with_policy else None
    chosen = chosen_controllers(settings, config, actor)
    pair = None
    if "replay" in settings.scenarios:
        pair = load_recorded_pair(settings.events or bundled(SAMPLE_EVENTS), settings.replay_event)
    with _status("running validation scenarios", quiet):
        metrics = validate(
            chosen,
            out,
            config=config,
            profile=river,
            scenarios=settings.scenarios,
            episodes=settings.episodes,
            seed=settings.seed,
            replay=pair,
            variants=settings.variants,
            variant_config=settings.variant_ranges,
        )
    write_settings(out, settings, folder if with_policy else None)
    return metrics


@app.command("select")
def select_command(
    policies: Annotated[
        list[Path], typer.Argument(help="Policy folders to compare (e.g. runs/x/seed_*).")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Report folder.")],
    episodes: Annotated[
        int, typer.Option(help="AR(1) episodes of the suite.")
    ] = SelectionConfig.episodes,
    variants: Annotated[
        int, typer.Option(help="Drawn variants of each of sine, rhine and platoon.")
    ] = SelectionConfig.variants,
    seed: Annotated[
        int,
        typer.Option(help="Seed of the suite (never validate's report seed 2000000)."),
    ] = SelectionConfig.seed,
    gap_floor: Annotated[
        float, typer.Option(help="Worst minimum gaps at or above this rank equal, m.")
    ] = SelectionConfig.gap_floor_m,
    max_rms_power_rate: Annotated[
        float, typer.Option(help="Comfort limit of the ranking, W/s.")
    ] = SelectionConfig.max_rms_power_rate_w_s,
    min_reward_share: Annotated[
        float,
        typer.Option(help="A policy follows at this share of the IDM's AR(1) reward or more."),
    ] = SelectionConfig.min_reward_share,
    replays_per_direction: Annotated[
        int,
        typer.Option(help="Recorded pairs replayed per direction, the longest events (0: none)."),
    ] = SelectionConfig.replays_per_direction,
    min_speed: Annotated[
        float,
        typer.Option(
            help="A policy follows only if no follower outside the AR(1) episodes falls below "
            "this speed over ground, m/s."
        ),
    ] = SelectionConfig.min_speed_over_ground_ms,
    max_settled_gap: Annotated[
        float,
        typer.Option(
            help="A policy follows only if the sine and Rhine cases settle within this, m."
        ),
    ] = SelectionConfig.max_settled_gap_m,
    events: Annotated[
        Path | None,
        typer.Option(
            help="Events file (`extract` samples) of the replays. "
            "Default: the bundled synthetic day's events."
        ),
    ] = None,
    with_idm: Annotated[
        bool,
        typer.Option(
            "--with-idm", help="Also screen the IDM baseline, as a reference row of the ranking."
        ),
    ] = False,
    rank_by: Annotated[
        str,
        typer.Option(
            help="worst_min_gap (the issue's rule) or pass_chance (the chance that a fresh set "
            "of AR(1) batches passes the AR(1) targets; needs --episodes of one set or more)."
        ),
    ] = SelectionConfig.rank_by,
    targets_config: Annotated[
        Path | None,
        typer.Option(
            help="AR(1) targets and set size of the pass chance (TOML, TargetConfig's keys). "
            "Default: issue 17's, 3 batches of 500."
        ),
    ] = None,
    chance_config: Annotated[
        Path | None,
        typer.Option(help="Draws, resamples, level and seed (TOML, ChanceConfig's keys)."),
    ] = None,
    workers: Annotated[int, typer.Option(help="Processes side by side (one per core).")] = 1,
    profile: Annotated[
        Path | None,
        typer.Option(help="River profile of the Rhine scenarios. Default: the bundled sample."),
    ] = None,
    km_falls_downstream: KmFallsOption = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or table.")] = False,
) -> None:
    """Rank trained policies on a selection suite of their own, apart from the report.

    Every policy runs the fixed validation world at the selection seed (AR(1) episodes, the
    sine, Rhine and platoon cases, drawn variants of each, and replays of the events file's
    longest recorded pairs up- and downstream). Policies that do not follow (AR(1) study
    reward below --min-reward-share of the IDM's, or a follower slower than --min-speed over
    ground in a case, variant or replay: drifting back with the stream, or a sine or Rhine
    case settled farther behind than --max-settled-gap) rank last; then fewest
    collisions and groundings, worst minimum gap (equal at or above --gap-floor), comfort
    (largest RMS power rate within --max-rms-power-rate), and the AR(1) study reward.
    With at least one set of AR(1) batches in the suite (1 500 episodes), selection.csv
    also holds each policy's chance that a fresh set passes the AR(1) targets, and
    --rank-by pass_chance ranks by it after the unsafe runs outside AR(1).
    Report the chosen one with `aisfollow validate` at other seeds. Writes selection.csv
    and suite_metrics.parquet.
    See docs/select.md.

    **Example**

        aisfollow select runs/coast/seed_* --workers 2 --out reports/select
        aisfollow select models/a models/b --episodes 20000 --rank-by pass_chance \
            --with-idm --out reports/select_chance
    """
    with _errors():
        from ais_follow.river.profile import load_profile
        from ais_follow.validation.scenarios import load_recorded_pairs
        from ais_follow.validation.selection import select_policies
        from ais_follow.validation.targets import TargetConfig

        settings = SelectionConfig(
            seed=seed,
            episodes=episodes,
            variants=variants,
            gap_floor_m=gap_floor,
            max_rms_power_rate_w_s=max_rms_power_rate,
            min_reward_share=min_reward_share,
            replays_per_direction=replays_per_direction,
            min_speed_over_ground_ms=min_speed,
            max_settled_gap_m=max_settled_gap,
            rank_by=rank_by,
        )
        targets = load_config(TargetConfig, targets_config)
        chance = load_config(ChanceConfig, chance_config)
        replays = (
            load_recorded_pairs(events or bundled(SAMPLE_EVENTS), replays_per_direction)
            if replays_per_direction > 0
            else []
        )
        with _progress(quiet) as progress:
            task = progress.add_task("screening policies", total=len(policies) + int(with_idm))
            ranked = select_policies(
                policies,
                out,
                load_profile(
                    profile or bundled(SAMPLE_PROFILE),
                    km_increases_downstream=not km_falls_downstream,
                ),
                settings,
                workers=workers,
                progress=lambda done, total: progress.update(task, completed=done),
                replays=replays,
                with_idm=with_idm,
                targets=targets,
                chance=chance,
            )
    if not quiet:
        columns = [
            "policy",
            "follows",
            "unsafe_runs",
            "runs",
            "worst_min_gap_m",
            "min_speed_ms",
            "max_rms_power_rate_w_s",
            "ar1_mean_study_reward",
            "sine_settled_gap_m",
            "max_string_stability_ratio",
        ]
        columns += [c for c in ("chance_ar1_all",) if c in ranked]
        _say(ranked[columns].to_string(index=False))
        _say(f"best first; selection.csv written to {out}")


@app.command("targets")
def targets_command(
    reports: Annotated[
        list[Path], typer.Argument(help="Validate report folders (e.g. reports/val_*).")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
    config: Annotated[
        Path | None,
        typer.Option(help="Thresholds (TOML, TargetConfig's keys). Default: issue 17's."),
    ] = None,
    strict: Annotated[
        bool, typer.Option("--strict", help="Exit with status 1 if any target fails.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No table.")] = False,
) -> None:
    """Check issue 17's Done-when targets on validate reports.

    Reads each folder's metrics.csv, ar1_episodes.csv and variants.csv (and the seed from
    its validate.toml) and checks every target: no collision or grounding in the default
    cases, in --variants 50 of each varied scenario and in three AR(1) batches of 500 at
    distinct seeds; the AR(1) least gap; the sine settled gap; the Rhine least gap; the
    platoon's string stability; the RMS power rate of every run; the AR(1) study reward
    against the IDM's. A target is pass, fail, or not measured (the reports hold too
    little). Writes targets.csv and targets.md. See docs/targets.md.

    **Example**

        aisfollow validate --policy models/x --variants 50 --seed 4000000 --out reports/a
        aisfollow validate --policy models/x --scenarios ar1 --seed 4000001 --out reports/b
        aisfollow validate --policy models/x --scenarios ar1 --seed 4000002 --out reports/c
        aisfollow targets reports/a reports/b reports/c --out reports/targets
    """
    with _errors():
        from ais_follow.validation.targets import FAIL, TargetConfig
        from ais_follow.validation.targets_job import targets_report

        table = targets_report(reports, out, load_config(TargetConfig, config))
    if not quiet:
        _say((out / "targets.md").read_text())
    if strict and (table["status"] == FAIL).any():
        raise typer.Exit(1)


@app.command("pass-chance")
def pass_chance_command(
    ctx: typer.Context,
    reports: Annotated[
        list[Path],
        typer.Argument(help="Validate report folders with AR(1) episodes (pooled)."),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
    config: Annotated[
        Path | None,
        typer.Option(help="Thresholds (TOML, TargetConfig's keys). Default: issue 17's."),
    ] = None,
    chance_config: Annotated[
        Path | None,
        typer.Option(help="Draws, resamples, level and seed (TOML, ChanceConfig's keys)."),
    ] = None,
    draws: Annotated[
        int, typer.Option(help="Sets drawn for the reward and the targets together.")
    ] = ChanceConfig.draws,
    resamples: Annotated[
        int, typer.Option(help="Bootstrap resamples of the episodes for their intervals.")
    ] = ChanceConfig.resamples,
    seed: Annotated[int, typer.Option(help="Seed of the draws.")] = ChanceConfig.seed,
    versus: Annotated[
        list[Path] | None,
        typer.Option(
            help="A report of another controller at the same seeds (repeat for each): the "
            "difference of the chances, with its paired interval."
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No table.")] = False,
) -> None:
    """Estimate the chance that a fresh set of AR(1) batches passes issue 17's targets.

    The Done-when's AR(1) targets are checked on three batches of 500 episodes, and a single
    episode can fail them. From a large screening batch (or several, pooled) this estimates
    the chance that a fresh set passes each AR(1) target (no collision or grounding, the
    least gap, the RMS power rate, the reward against the IDM) and all of them together, for
    the policy and the IDM beside it, with intervals. --versus compares with another
    controller's reports at the same seeds, on the same drawn sets. Writes pass_chance.csv
    and pass_chance.md. See docs/pass-chance.md.

    **Example**

        aisfollow validate --policy models/x --scenarios ar1 --episodes 20000 \
            --seed 2100000 --out reports/screen
        aisfollow pass-chance reports/screen --out reports/screen_chance
        aisfollow pass-chance reports/screen --versus reports/screen_other --out reports/c
    """
    with _errors():
        from ais_follow.validation.targets import TargetConfig
        from ais_follow.validation.targets_job import pass_chance_report

        given = _given(ctx, draws="draws", resamples="resamples", seed="seed")
        settings = dataclasses.replace(load_config(ChanceConfig, chance_config), **given)
        pass_chance_report(reports, out, load_config(TargetConfig, config), settings, versus or ())
    if not quiet:
        _say((out / "pass_chance.md").read_text())


if __name__ == "__main__":  # pragma: no cover
    app()
