"""``aisfollow``: the command line. Each command parses options and calls the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import pandas as pd
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ais_follow import __version__
from ais_follow.ais_input import FORMATS, load_column_map
from ais_follow.cleaning import CleaningConfig
from ais_follow.errors import AisFollowError
from ais_follow.ingest import IngestOptions, IngestReport, expand_inputs, ingest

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
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar or tables.")
    ] = False,
) -> None:
    """Read AIS files, clean them, and write canonical tracks plus a cleaning report.

    Every dropped or altered row is counted by reason in the report.

    **Example**

        aisfollow ingest day.nmea dma_2024-05-01.csv --out tracks.parquet --report cleaning.json
    """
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
        with Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            console=console,
            disable=quiet,
            transient=True,
        ) as progress:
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


if __name__ == "__main__":  # pragma: no cover
    app()
