"""River axis and profile: loading, validation and linear referencing."""

from __future__ import annotations

import json
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import shapely

from ais_follow.errors import InputError
from ais_follow.river.axis import load_axis, utm_crs_for
from ais_follow.river.profile import load_profile, profile_from_table

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "middle_rhine"


def write_geojson(path: Path, features: list[dict]) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


def line_feature(coords, **props) -> dict:
    return {
        "type": "Feature",
        "properties": props,
        "geometry": {"type": "LineString", "coordinates": coords},
    }


def point_feature(lon, lat, km) -> dict:
    return {
        "type": "Feature",
        "properties": {"km": km},
        "geometry": {"type": "Point", "coordinates": [lon, lat]},
    }


def test_sample_middle_rhine_axis_hits_its_landmarks() -> None:
    axis = load_axis(SAMPLE / "axis.geojson")
    assert axis.crs.to_epsg() == 25832
    assert axis.km_range == (528.0, 591.5)
    # Kaub gauge and Koblenz gauge sit on the axis at their kilometres
    pos = axis.locate(np.array([50.0856, 50.3586]), np.array([7.7650, 7.6046]))
    np.testing.assert_allclose(pos.km, [546.2, 591.5], atol=0.01)
    np.testing.assert_allclose(pos.offset_m, [0.0, 0.0], atol=1.0)


def test_offset_sign_is_starboard_looking_downstream() -> None:
    axis = load_axis(SAMPLE / "axis.geojson")
    km = np.array([540.0])
    x, y = axis.xy_at(km, np.array([50.0]))
    pos = axis.locate_xy(x, y)
    np.testing.assert_allclose(pos.offset_m, 50.0, atol=1e-6)
    np.testing.assert_allclose(pos.km, 540.0, atol=1e-6)
    east = axis.to_lonlat(*axis.xy_at(km, np.array([0.0])))
    starboard = axis.to_lonlat(x, y)
    bearing = axis.bearing_at(km)[0]  # about north-west here
    assert 270 < bearing < 360
    assert starboard[0][0] > east[0][0]  # starboard of a north-westward river lies to the east


def test_km_start_line_and_danube_style_kilometres(tmp_path: Path) -> None:
    coords = [[16.0, 48.0], [16.0, 48.1]]  # about 11 km north
    path = write_geojson(
        tmp_path / "a.geojson",
        [line_feature(coords, km_start=1900.0, km_increases_downstream=False)],
    )
    axis = load_axis(path)
    assert axis.crs == utm_crs_for(16.0, 48.05)
    pos = axis.locate(np.array([48.05]), np.array([16.001]))
    assert pos.km[0] == pytest.approx(1900.0 + axis.line.length / 2000.0, abs=0.01)
    # km grow northward but shrink downstream: downstream is south, and east is port
    assert axis.downstream_sign == -1.0
    assert pos.offset_m[0] < 0
    assert 179 < pos.bearing_deg[0] < 181


def test_bad_axis_files(tmp_path: Path) -> None:
    coords = [[7.0, 50.0], [7.0, 50.1]]
    with pytest.raises(InputError, match="no such file"):
        load_axis(tmp_path / "missing.geojson")
    polygon = {
        "type": "Feature",
        "properties": {},
        "geometry": {"type": "Polygon", "coordinates": [[[7, 50], [7.1, 50], [7, 50.1], [7, 50]]]},
    }
    with pytest.raises(InputError, match=r"unexpected geometry type\(s\) \['Polygon'\]"):
        load_axis(write_geojson(tmp_path / "poly.geojson", [polygon, line_feature(coords)]))
    with pytest.raises(InputError, match="no LineString"):
        load_axis(write_geojson(tmp_path / "pts.geojson", [point_feature(7, 50, 1.0)]))
    with pytest.raises(InputError, match="km_start"):
        load_axis(write_geojson(tmp_path / "nokm.geojson", [line_feature(coords)]))
    unordered = [
        line_feature(coords),
        point_feature(7, 50.0, 1.0),
        point_feature(7, 50.05, 3.0),
        point_feature(7, 50.1, 2.0),
    ]
    with pytest.raises(InputError, match="not monotone"):
        load_axis(write_geojson(tmp_path / "unordered.geojson", unordered))
    no_crs = gpd.GeoDataFrame({"km_start": [1.0]}, geometry=[shapely.LineString(coords)], crs=None)
    with pytest.warns(UserWarning, match="crs"):
        no_crs.to_file(tmp_path / "nocrs.gpkg", driver="GPKG")
    with pytest.raises(InputError, match="no CRS"):
        load_axis(tmp_path / "nocrs.gpkg")
    apart = gpd.GeoDataFrame(
        {"km_start": [1.0, 1.0]},
        geometry=[shapely.LineString(coords), shapely.LineString([[8, 50], [8, 50.1]])],
        crs=4326,
    )
    apart.to_file(tmp_path / "apart.shp")
    with pytest.raises(InputError, match="one connected line"):
        load_axis(tmp_path / "apart.shp")


def test_profile_grid_interpolation_and_edges() -> None:
    table = pd.DataFrame(
        {
            "km": [0.0, 0.0, 10.0, 10.0],
            "offset_m": [-100.0, 100.0, -100.0, 100.0],
            "depth_m": [2.0, 4.0, 6.0, 8.0],
            "width_m": [200.0] * 4,
            "stream_ms": [1.0, 2.0, 1.0, 2.0],
        }
    )
    profile = profile_from_table(table)
    state = profile.sample(np.array([5.0, 5.0, 20.0]), np.array([0.0, 100.0, 500.0]))
    np.testing.assert_allclose(state.depth_m, [5.0, 6.0, 8.0])  # bilinear; held at the edge
    np.testing.assert_allclose(state.stream_ms, [1.5, 2.0, 2.0])
    np.testing.assert_allclose(state.area_m2, [1000.0, 1200.0, 1600.0])  # width x depth


def test_profile_sampling_is_scipys_bilinear_interpolation() -> None:
    from scipy.interpolate import RegularGridInterpolator

    profile = load_profile(SAMPLE / "profile.csv")
    rng = np.random.default_rng(0)
    km = rng.uniform(profile.km[0] - 2, profile.km[-1] + 2, 500)
    offset = rng.uniform(-200.0, 200.0, 500)
    state = profile.sample(km, offset)
    assert profile.offset_m is not None
    points = np.column_stack(
        [
            np.clip(km, profile.km[0], profile.km[-1]),
            np.clip(offset, profile.offset_m[0], profile.offset_m[-1]),
        ]
    )
    for name in ("depth_m", "width_m", "area_m2", "stream_ms"):
        grid = RegularGridInterpolator((profile.km, profile.offset_m), profile.values[name])
        np.testing.assert_allclose(getattr(state, name), grid(points), rtol=1e-12, atol=1e-9)


def test_sample_profile_varies_across_the_channel() -> None:
    profile = load_profile(SAMPLE / "profile.csv")
    mid = profile.sample(np.array([560.0]), np.array([0.0]))
    side = profile.sample(np.array([560.0]), np.array([100.0]))
    assert mid.stream_ms[0] > side.stream_ms[0]
    assert mid.depth_m[0] > side.depth_m[0]
    fast = profile.sample(np.array([530.8, 554.6]), np.array([0.0, 0.0])).stream_ms
    assert (fast > 1.9).all()  # Binger Loch and Loreley


def test_bad_profiles(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("km,depth_m\n1,2\n")
    with pytest.raises(InputError, match=r"missing column\(s\) \['stream_ms'\]"):
        load_profile(path)
    path.write_text("km,depth_m,width_m,stream_ms\n1,2,100,1\n2,x,100,1\n")
    with pytest.raises(InputError, match="line 3"):
        load_profile(path)
    path.write_text("km,depth_m,width_m,stream_ms\n1,-2,100,1\n2,2,100,1\n")
    with pytest.raises(InputError, match="depth_m must be positive"):
        load_profile(path)
    path.write_text(
        "km,offset_m,depth_m,width_m,stream_ms\n1,0,2,100,1\n1,5,2,100,1\n2,0,2,100,1\n"
    )
    with pytest.raises(InputError, match="full grid"):
        load_profile(path)


def test_fast_projection_matches_shapely() -> None:
    axis = load_axis(SAMPLE / "axis.geojson")
    rng = np.random.default_rng(7)
    km = rng.uniform(*axis.km_range, 20_000)
    x, y = axis.xy_at(km, rng.uniform(-600, 600, km.size))
    expected = shapely.line_locate_point(axis.line, shapely.points(x, y))
    np.testing.assert_allclose(axis.project(x, y), expected, atol=1e-6)
