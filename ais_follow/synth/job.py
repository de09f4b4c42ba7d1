"""Synthetic Middle Rhine AIS with ground truth (``aisfollow synth``).

:mod:`ais_follow.synth.traffic` moves the vessels; this module turns their true states into AIS as a
receiver would log it, and writes it with the truth:

- report intervals of Class A inland transponders (irregular, 2 to 10 s) and of Class B
  small craft (30 s); GPS noise of a few metres; SOG rounded to 0.1 kn; COG and heading noise;
- the antenna where the AIS dimensions A/B/C/D put it, not at the hull centre;
- dropped reports and short outages; a few duplicate and out-of-order receptions; a few
  'not available' sentinels;
- static data: type 5 and Inland AIS type 8 (Class A), type 24 A/B (Class B) every 6 minutes
  in NMEA; the same fields as columns in CSV and Parquet;
- anonymised ids: MMSIs 100000001 and up (MID 100 belongs to no country).

Outputs in ``--out``: ``ais.parquet`` (canonical columns, raw values), ``ais.csv`` (Danish
Maritime Authority layout), ``ais.nmea`` (``!AIVDM`` with tag-block times), ``truth.parquet``
(every vessel every 10 s: true position, speeds, leader, gap, time gap, following flag),
``vessels.parquet`` (the fleet with each vessel's drawn desired time gap) and
``synth.json`` (settings and counts).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ais_follow import __version__
from ais_follow.atomic import atomic_path, write_json_atomic
from ais_follow.events.config import ExtractConfig
from ais_follow.ingest.schema import KNOT_MS, STATIC_FIELDS
from ais_follow.river.axis import RiverAxis
from ais_follow.river.profile import RiverProfile
from ais_follow.synth.config import AisRealism, SynthConfig
from ais_follow.synth.leaders import leaders_by_time
from ais_follow.synth.traffic import make_fleet, progress_to_km, simulate

TRUTH_GRID_S = 10.0
STATIC_INTERVAL_S = 360.0


def _interp_at(
    codes: np.ndarray,
    t: np.ndarray,
    values: dict[str, np.ndarray],
    q_codes: np.ndarray,
    q_t: np.ndarray,
) -> dict[str, np.ndarray]:
    """Linear interpolation of per-vessel series (sorted by code, time) at query times."""
    span = float(max(t.max(), q_t.max()) - min(t.min(), q_t.min())) + 1.0
    base = min(t.min(), q_t.min())
    key = codes * span + (t - base)
    q_key = q_codes * span + (q_t - base)
    right = np.clip(np.searchsorted(key, q_key), 1, len(key) - 1)
    left = right - 1
    gap = t[right] - t[left]
    w = np.clip(np.where(gap > 0, (q_t - t[left]) / np.where(gap > 0, gap, 1), 0.0), 0.0, 1.0)
    return {k: v[left] + w * (v[right] - v[left]) for k, v in values.items()}


def class_a_interval_s(speed_ms: np.ndarray, realism: AisRealism) -> np.ndarray:
    """Class A report interval (s) at speeds over ground (m/s), by the realism's table."""
    speeds = np.array([pair[0] for pair in realism.class_a_intervals_s])
    intervals = np.array([pair[1] for pair in realism.class_a_intervals_s])
    return intervals[np.searchsorted(speeds, np.asarray(speed_ms, float), side="right") - 1]


def _report_times(
    fleet: pd.DataFrame, states: pd.DataFrame, realism: AisRealism, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Whole-second report times of each vessel inside its recorded span, with losses.

    A Class A vessel reports at the interval its speed asks for (the integral of the
    reporting rate over its states reaches the next jittered level), Class B every
    ``class_b_interval_s``; then random drops and outages are cut out.
    """
    codes, times = [], []
    vessel_of = states["vessel"].to_numpy()
    starts = np.flatnonzero(np.r_[True, vessel_of[1:] != vessel_of[:-1]])
    ends = np.r_[starts[1:], len(vessel_of)]
    t_all, v_all = states["t_s"].to_numpy(), states["speed_ms"].to_numpy()
    for first, last in zip(starts, ends, strict=True):
        vessel = int(vessel_of[first])
        t_states, speed = t_all[first:last], v_all[first:last]
        if fleet["ais_class"].iloc[vessel] == "B":
            interval = np.full(len(speed), realism.class_b_interval_s)
        else:
            interval = class_a_interval_s(speed, realism)
        step_s = np.r_[np.diff(t_states), 1.0] if len(t_states) > 1 else np.ones(1)
        reports_so_far = np.cumsum(step_s / interval)
        n_levels = int(reports_so_far[-1]) + 2
        levels = rng.uniform(0, 1) + np.cumsum(rng.uniform(0.9, 1.1, n_levels)) - 1.0
        at = np.searchsorted(reports_so_far, levels[levels < reports_so_far[-1]])
        t = np.unique(np.floor(t_states[at]))
        keep = rng.random(len(t)) >= realism.drop_share
        t0, t1 = t_states[0], t_states[-1]
        expected = realism.outages_per_vessel_day * (t1 - t0) / 86_400.0
        for _ in range(rng.poisson(expected)):
            start = rng.uniform(t0, t1)
            keep &= ~((t >= start) & (t < start + rng.uniform(*realism.outage_s)))
        codes.append(np.full(int(keep.sum()), vessel))
        times.append(t[keep])
    return np.concatenate(codes), np.concatenate(times)


def gps_bias_m(
    states: pd.DataFrame, realism: AisRealism, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Each vessel's slowly varying GPS error (m, per axis) at its states.

    An Ornstein-Uhlenbeck process of standard deviation ``gps_bias_m`` and correlation time
    ``gps_bias_tau_s``, started in its stationary law, per vessel on its (regular) states.
    """
    from scipy.signal import lfilter

    vessel_of = states["vessel"].to_numpy()
    t_s = states["t_s"].to_numpy()
    out = np.zeros((2, len(t_s)))
    if realism.gps_bias_m == 0 or len(t_s) == 0:
        return out[0], out[1]
    starts = np.flatnonzero(np.r_[True, vessel_of[1:] != vessel_of[:-1]])
    ends = np.r_[starts[1:], len(t_s)]
    for first, last in zip(starts, ends, strict=True):
        step_s = float(np.median(np.diff(t_s[first:last]))) if last - first > 1 else 1.0
        keep = math.exp(-step_s / realism.gps_bias_tau_s)
        innovation = realism.gps_bias_m * math.sqrt(1 - keep**2)
        for axis in range(2):
            shocks = rng.normal(0, 1, last - first)
            start = rng.normal(0, realism.gps_bias_m)
            series, _ = lfilter([innovation], [1.0, -keep], shocks, zi=[keep * start])
            out[axis, first:last] = series
    return out[0], out[1]


def render_reports(
    fleet: pd.DataFrame,
    states: pd.DataFrame,
    axis: RiverAxis,
    realism: AisRealism,
    rng: np.random.Generator,
) -> pd.DataFrame:
    """AIS position reports (canonical columns, raw values incl. sentinels) from true states.

    Returns
    -------
    pandas.DataFrame
        ``vessel`` (fleet row), ``t_s`` and the canonical report fields, in reception order
        (by time, with the duplicates and swaps of ``realism``).
    """
    states = states.sort_values(["vessel", "t_s"]).reset_index(drop=True)
    codes, t = _report_times(fleet, states, realism, rng)
    bias_x, bias_y = gps_bias_m(states, realism, rng)
    series = {k: states[k].to_numpy() for k in ("centre_m", "offset_m", "speed_ms")}
    series |= {"heading_offset_deg": states["heading_offset_deg"].to_numpy()}
    series |= {"bias_x": bias_x, "bias_y": bias_y}
    s = _interp_at(states["vessel"].to_numpy(), states["t_s"].to_numpy(), series, codes, t)
    f = fleet.iloc[codes]
    d = f["direction"].to_numpy().astype(float)
    antenna_m = s["centre_m"] + d * (f["length_m"].to_numpy() / 2 - f["to_bow_m"].to_numpy())
    antenna_offset = s["offset_m"] + d * (f["to_port_m"].to_numpy() - f["beam_m"].to_numpy() / 2)
    km = progress_to_km(axis, antenna_m)
    x, y = axis.xy_at(km, antenna_offset)
    x = x + s["bias_x"] + rng.normal(0, realism.gps_noise_m, len(x))
    y = y + s["bias_y"] + rng.normal(0, realism.gps_noise_m, len(y))
    lon, lat = axis.to_lonlat(x, y)
    course = (axis.bearing_at(km) + np.where(d > 0, 0.0, 180.0) + s["heading_offset_deg"]) % 360.0
    sog_kn = np.round(
        np.maximum(s["speed_ms"] + rng.normal(0, realism.sog_noise_ms, len(t)), 0) / KNOT_MS, 1
    )
    reports = pd.DataFrame(
        {
            "vessel": codes,
            "t_s": t,
            "lat": np.round(lat, 6),
            "lon": np.round(lon, 6),
            "sog_kn": sog_kn,
            "cog_deg": np.round((course + rng.normal(0, realism.cog_noise_deg, len(t))) % 360.0, 1),
            "heading_deg": np.round(
                (course + rng.normal(0, realism.heading_noise_deg, len(t))) % 360.0
            )
            % 360,
        }
    )
    n = len(reports)
    sentinel = rng.random(n) < realism.sentinel_share
    reports.loc[sentinel, "sog_kn"] = 102.3
    reports.loc[rng.random(n) < realism.sentinel_share, "heading_deg"] = 511
    no_position = rng.random(n) < realism.sentinel_share / 2
    reports.loc[no_position, ["lat", "lon"]] = [91.0, 181.0]
    reports = reports.sort_values(["t_s", "vessel"], kind="stable").reset_index(drop=True)
    return _reception_defects(reports, realism, rng)


def _reception_defects(
    reports: pd.DataFrame, realism: AisRealism, rng: np.random.Generator
) -> pd.DataFrame:
    """Swap a few neighbouring receptions and receive a few reports twice."""
    n = len(reports)
    order = np.arange(n)
    swap = np.flatnonzero(rng.random(max(n - 1, 0)) < realism.out_of_order_share)
    swap = swap[np.r_[True, np.diff(swap) > 1]] if len(swap) else swap  # no chained swaps
    order[swap], order[swap + 1] = order[swap + 1], order[swap].copy()
    duplicates = np.flatnonzero(rng.random(n) < realism.duplicate_share)
    order = np.insert(order, duplicates + 1, order[duplicates])
    return reports.iloc[order].reset_index(drop=True)


def truth_table(
    fleet: pd.DataFrame,
    states: pd.DataFrame,
    axis: RiverAxis,
    max_speed_diff_ms: float = ExtractConfig.max_speed_diff_ms,
    max_gap_m: float = ExtractConfig.max_gap_m,
) -> pd.DataFrame:
    """True leaders, gaps, time gaps and two following flags every 10 s.

    Computed on the exact simulated states (no AIS noise) with the test bed's own leader
    logic (:mod:`ais_follow.synth.leaders`), never the detector's:

    - ``following``: the study's physical definition: the nearest vessel ahead in the same
      direction whose hull overlaps laterally, ``0 < gap <= max_gap`` and
      ``|v_follower - v_leader| < max_speed_diff`` (speeds over ground along the axis);
    - ``deliberate``: the traffic model's state: the vessel keeps its drawn time gap behind
      that same leader (it may be outside the physical definition while it closes in or
      falls back, and a free vessel at a similar speed may be inside it).
    """
    on_grid = np.isclose(np.mod(states["t_s"].to_numpy(), TRUTH_GRID_S), 0.0)
    grid = states[on_grid].reset_index(drop=True)
    vessel = grid["vessel"].to_numpy()
    f = fleet.iloc[vessel]
    d = f["direction"].to_numpy().astype(np.int8)
    centre = grid["centre_m"].to_numpy()
    half_beam = f["beam_m"].to_numpy() / 2
    offset = grid["offset_m"].to_numpy()
    time_key = np.round(grid["t_s"].to_numpy() / TRUTH_GRID_S).astype(np.int64)
    length = f["length_m"].to_numpy()
    leader, gap = leaders_by_time(
        time_key, d, centre, length, offset - half_beam, offset + half_beam
    )
    has = leader >= 0
    li = np.maximum(leader, 0)
    gap = np.where(has, gap, np.nan)
    v = grid["speed_ms"].to_numpy()
    dv = np.where(has, v - v[li], np.nan)
    v_tw = grid["speed_through_water_ms"].to_numpy()
    time_gap = np.where(has & (v_tw > 0.5), gap / np.where(v_tw > 0.5, v_tw, 1.0), np.nan)
    following = has & (gap > 0) & (gap <= max_gap_m) & (np.abs(dv) < max_speed_diff_ms)
    deliberate = has & grid["engaged"].to_numpy(bool) & (grid["target"].to_numpy() == vessel[li])
    ids = fleet["vessel_id"].to_numpy()
    return pd.DataFrame(
        {
            "t_s": grid["t_s"].to_numpy(),
            "vessel_id": ids[vessel],
            "direction": np.where(d > 0, "downstream", "upstream"),
            "km": progress_to_km(axis, centre),
            "offset_m": offset,
            "speed_ms": v,
            "speed_through_water_ms": v_tw,
            "stream_ms": grid["stream_ms"].to_numpy(),
            "leader_id": np.where(has, ids[vessel[li]], None),
            "gap_m": gap,
            "speed_diff_ms": dv,
            "time_gap_s": time_gap,
            "following": following,
            "deliberate": deliberate,
            "drawn_time_gap_s": f["drawn_time_gap_s"].to_numpy(),
        }
    )


DIMENSION_FIELDS = ("length_m", "beam_m", "to_bow_m", "to_stern_m", "to_port_m", "to_starboard_m")
"""Static fields a vessel that sends no dimensions leaves 'not available'."""


def as_broadcast(fleet: pd.DataFrame) -> pd.DataFrame:
    """The fleet as its AIS tells it: no dimensions (NaN) where ``sends_dimensions`` is off."""
    out = fleet.copy()
    silent = ~out["sends_dimensions"].to_numpy(bool)
    for name in DIMENSION_FIELDS:
        out[name] = np.where(silent, np.nan, out[name].to_numpy(float))
    return out


def _whole(value: float) -> int:
    """An AIS dimension field: whole metres, 0 for not available."""
    return 0 if math.isnan(value) else int(value)


def _static_columns(fleet: pd.DataFrame, vessel: np.ndarray) -> dict[str, np.ndarray]:
    """Static fields per report as a provider would export them (Class B sends no draught)."""
    f = as_broadcast(fleet).iloc[vessel]
    columns = {name: f[name].to_numpy() for name in STATIC_FIELDS}
    class_b = f["ais_class"].to_numpy() == "B"
    columns["draught_m"] = np.where(class_b, np.nan, columns["draught_m"])
    columns["eri_ship_type"] = np.where(class_b, np.nan, columns["eri_ship_type"])
    return columns


def write_parquet(
    path: Path, reports: pd.DataFrame, fleet: pd.DataFrame, start: pd.Timestamp
) -> None:
    """AIS as canonical columns with raw values (sentinels in SI units, e.g. SOG 52.6 m/s)."""
    table = pd.DataFrame(
        {
            "vessel_id": fleet["vessel_id"].to_numpy()[reports["vessel"].to_numpy()],
            "time": start + pd.to_timedelta(reports["t_s"].to_numpy(), unit="s"),
            "lat": reports["lat"].to_numpy(),
            "lon": reports["lon"].to_numpy(),
            "sog_ms": reports["sog_kn"].to_numpy() * KNOT_MS,
            "cog_deg": reports["cog_deg"].to_numpy(),
            "heading_deg": reports["heading_deg"].to_numpy(),
            **_static_columns(fleet, reports["vessel"].to_numpy()),
        }
    )
    with atomic_path(path) as tmp:
        table.to_parquet(tmp, index=False)


def write_dma_csv(
    path: Path, reports: pd.DataFrame, fleet: pd.DataFrame, start: pd.Timestamp
) -> None:
    """AIS in the Danish Maritime Authority CSV layout (knots, dd/mm/yyyy times)."""
    from ais_follow.ingest.readers.formats import DMA_COLUMNS

    vessel = reports["vessel"].to_numpy()
    f = as_broadcast(fleet).iloc[vessel]
    times = (start + pd.to_timedelta(reports["t_s"].to_numpy(), unit="s")).strftime(
        "%d/%m/%Y %H:%M:%S"
    )
    table = pd.DataFrame(
        {
            "# Timestamp": times,
            "Type of mobile": np.where(f["ais_class"].to_numpy() == "B", "Class B", "Class A"),
            "MMSI": f["vessel_id"].to_numpy(),
            "Latitude": reports["lat"].to_numpy(),
            "Longitude": reports["lon"].to_numpy(),
            "Navigational status": "Under way using engine",
            "ROT": "",
            "SOG": reports["sog_kn"].to_numpy(),
            "COG": reports["cog_deg"].to_numpy(),
            "Heading": reports["heading_deg"].to_numpy().astype(int),
            "IMO": "Unknown",
            "Callsign": "Unknown",
            "Name": "Unknown",
            "Ship type": np.where(f["kind"].to_numpy() == "small", "Pleasure", "Cargo"),
            "Cargo type": "",
            "Width": f["beam_m"].to_numpy(),
            "Length": f["length_m"].to_numpy(),
            "Type of position fixing device": "GPS",
            "Draught": np.where(
                f["ais_class"].to_numpy() == "B", np.nan, f["draught_m"].to_numpy()
            ),
            "Destination": "Unknown",
            "ETA": "",
            "Data source type": "AIS",
            **{
                letter: pd.array(f[name].to_numpy(), dtype="Int64")
                for letter, name in zip(
                    "ABCD", ("to_bow_m", "to_stern_m", "to_port_m", "to_starboard_m"), strict=True
                )
            },
        }
    )
    with atomic_path(path) as tmp:
        table[list(DMA_COLUMNS)].to_csv(tmp, index=False)


def _tag(sentence: str, unix_s: int) -> str:
    body = f"s:aisfollow-synth,c:{unix_s}"
    checksum = functools.reduce(lambda a, b: a ^ b, body.encode(), 0)
    return f"\\{body}*{checksum:02X}\\{sentence}"


def _static_messages(row: pd.Series) -> list[dict[str, Any]]:
    """Static messages of one vessel: type 5 + Inland type 8 (Class A), or 24A + 24B."""
    mmsi = int(row["vessel_id"])
    dims = {
        "to_bow": _whole(row["to_bow_m"]),
        "to_stern": _whole(row["to_stern_m"]),
        "to_port": _whole(row["to_port_m"]),
        "to_starboard": _whole(row["to_starboard_m"]),
    }
    if row["ais_class"] == "B":
        return [
            {"type": 24, "mmsi": mmsi, "partno": 0, "shipname": f"SYNTH {mmsi % 10000}"},
            {"type": 24, "mmsi": mmsi, "partno": 1, "ship_type": int(row["ship_type"]), **dims},
        ]
    return [
        {
            "type": 5,
            "mmsi": mmsi,
            "shipname": f"SYNTH {mmsi % 10000}",
            "ship_type": int(row["ship_type"]),
            "draught": float(row["draught_m"]),
            "destination": "KOBLENZ",
            **dims,
        },
        {
            "type": 8,
            "mmsi": mmsi,
            "dac": 200,
            "fid": 10,
            "vin": f"{mmsi % 100_000_000:08d}",
            # pyais truncates to whole dm / cm when encoding; nudge so that it rounds
            "length": 0.0 if math.isnan(row["length_m"]) else float(row["length_m"]) + 0.01,
            "beam": 0.0 if math.isnan(row["beam_m"]) else round(float(row["beam_m"]), 1) + 0.01,
            "shiptype": int(row["eri_ship_type"]),
            "draught": float(row["draught_m"]) + 0.001,
            "loaded": 1,
        },
    ]


def write_nmea(
    path: Path,
    reports: pd.DataFrame,
    fleet: pd.DataFrame,
    start: pd.Timestamp,
    progress: Callable[[float], None] | None = None,
) -> None:
    """AIS as ``!AIVDM`` sentences with tag-block times, encoded with pyais."""
    from pyais.encode import encode_dict

    t0 = int(start.timestamp())
    statics = {i: _static_messages(row) for i, row in as_broadcast(fleet).iterrows()}
    next_static = reports.groupby("vessel")["t_s"].min().to_dict()
    ais_class = fleet["ais_class"].to_numpy()
    mmsi = fleet["vessel_id"].astype(int).to_numpy()
    seq = 0
    n = len(reports)
    with atomic_path(path) as tmp, tmp.open("w", encoding="ascii") as handle:
        columns = [
            reports[c].to_numpy()
            for c in ("vessel", "t_s", "lat", "lon", "sog_kn", "cog_deg", "heading_deg")
        ]
        for k, (vessel, t, lat, lon, sog, cog, heading) in enumerate(zip(*columns, strict=True)):
            unix = t0 + int(t)
            if t >= next_static[vessel]:
                next_static[vessel] = t + STATIC_INTERVAL_S
                for message in statics[vessel]:
                    seq = seq % 9 + 1
                    sentences = encode_dict(
                        message, talker_id="AI", sentence_type="VDM", radio_channel="B", seq_id=seq
                    )
                    handle.write(_tag(sentences[0], unix) + "\n")
                    handle.writelines(s + "\n" for s in sentences[1:])
            data = {
                "type": 18 if ais_class[vessel] == "B" else 1,
                "mmsi": int(mmsi[vessel]),
                "lat": float(lat),
                "lon": float(lon),
                "speed": float(sog),
                "course": float(cog),
                "heading": int(heading),
                "second": unix % 60,
            }
            for sentence in encode_dict(
                data, talker_id="AI", sentence_type="VDM", radio_channel="A"
            ):
                handle.write(_tag(sentence, unix) + "\n")
            if progress is not None and k % 20_000 == 0:
                progress(k / max(n, 1))


def synthesise(
    out_dir: str | Path,
    axis: RiverAxis,
    profile: RiverProfile,
    config: SynthConfig | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> dict[str, Any]:
    """Simulate traffic, render AIS, and write AIS files, truth and a summary to ``out_dir``.

    Parameters
    ----------
    out_dir
        Output folder (created).
    axis, profile
        The river section.
    config
        Settings; deterministic for a given ``config.traffic.seed``.
    progress
        Optional callback ``(stage, fraction)``.

    Returns
    -------
    dict
        The content of ``synth.json`` (settings, counts, files).
    """
    config = config or SynthConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(config.traffic.seed)
    fleet = make_fleet(config.traffic, rng, config.realism)
    if progress:
        progress("simulating traffic", 0.0)
    states = simulate(fleet, axis, profile, config.traffic)
    seen = np.unique(states["vessel"].to_numpy())
    fleet = fleet.iloc[seen].reset_index(drop=True)
    states["vessel"] = np.searchsorted(seen, states["vessel"].to_numpy())
    target = states["target"].to_numpy()  # the vessel followed, renumbered the same way
    states["target"] = np.where(target >= 0, np.searchsorted(seen, np.maximum(target, 0)), -1)
    if progress:
        progress("rendering AIS", 0.5)
    reports = render_reports(fleet, states, axis, config.realism, rng)
    truth = truth_table(fleet, states, axis)
    truth.insert(
        0, "time", pd.Timestamp(config.start) + pd.to_timedelta(truth.pop("t_s"), unit="s")
    )
    files = {}
    if "parquet" in config.formats:
        write_parquet(out / "ais.parquet", reports, fleet, pd.Timestamp(config.start))
        files["parquet"] = "ais.parquet"
    if "csv" in config.formats:
        write_dma_csv(out / "ais.csv", reports, fleet, pd.Timestamp(config.start))
        files["csv"] = "ais.csv"
    if "nmea" in config.formats:
        write_nmea(
            out / "ais.nmea",
            reports,
            fleet,
            pd.Timestamp(config.start),
            (lambda f: progress("writing NMEA", 0.6 + 0.4 * f)) if progress else None,
        )
        files["nmea"] = "ais.nmea"
    with atomic_path(out / "truth.parquet") as tmp:
        truth.to_parquet(tmp, index=False)
    with atomic_path(out / "vessels.parquet") as tmp:
        fleet.to_parquet(tmp, index=False)
    summary = {
        "vessels": len(fleet),
        "reports": len(reports),
        "truth_rows": len(truth),
        "true_following_samples": int(truth["following"].sum()),
        "files": {**files, "truth": "truth.parquet", "vessels": "vessels.parquet"},
        "settings": json.loads(json.dumps(asdict(config), default=str)),
        "aisfollow_version": __version__,
    }
    write_json_atomic(out / "synth.json", summary)
    return summary


def score_extraction(samples: pd.DataFrame, truth: pd.DataFrame) -> dict[str, float]:
    """Compare extracted following samples with the truth.

    Parameters
    ----------
    samples
        Extracted samples (``time``, ``follower_id``, ``leader_id``).
    truth
        The truth table (``time``, ``vessel_id``, ``leader_id``, ``following``).

    Returns
    -------
    dict
        ``recall``: share of true following samples (pair and grid time) found;
        ``false_share``: share of extracted samples not truly following with that leader;
        and the counts.
    """
    true = truth.loc[truth["following"], ["time", "vessel_id", "leader_id"]]
    true_keys = set(zip(true["time"], true["vessel_id"], true["leader_id"], strict=True))
    found = set(
        zip(
            samples["time"],
            samples["follower_id"].astype(str),
            samples["leader_id"].astype(str),
            strict=True,
        )
    )
    hits = len(true_keys & found)
    return {
        "true_samples": len(true_keys),
        "extracted_samples": len(found),
        "matched": hits,
        "recall": hits / len(true_keys) if true_keys else float("nan"),
        "false_share": (len(found) - hits) / len(found) if found else float("nan"),
    }
