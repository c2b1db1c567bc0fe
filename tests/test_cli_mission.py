"""Mission files as operators write them: drone positions in latitude / longitude (converted
into the fleet frame), and the geofence drawn on the plan's picture."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import cli, plot
from gcs_bezier.frames import FleetFrame
from gcs_bezier.mission import MissionError, load_mission, parse_mission

ROOT = Path(__file__).resolve().parents[1]
ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}
DEG_PER_M = math.degrees(1.0 / 6371000.0)  # on PX4's sphere, along a meridian


def _data(**extra: Any) -> dict[str, Any]:
    data = yaml.safe_load((ROOT / "examples" / "paper_ex2_five_drones.yaml").read_text())
    data["drones"] = data["drones"][:2]
    return {**data, "origin": dict(ORIGIN), **extra}


def test_lat_lon_positions_are_converted_into_the_fleet_frame() -> None:
    data = _data()
    ned = data["drones"][0]["goal"]["position"]
    lat, lon, alt = FleetFrame(**{f"origin_{k}": v for k, v in ORIGIN.items()}).to_geodetic(ned)
    data["drones"][0]["goal"] = {"lat": float(lat), "lon": float(lon), "alt": float(alt)}
    data["drones"][1]["start"] = {
        "lat": ORIGIN["lat"] + 10 * DEG_PER_M,  # 10 m north of the origin, 5 m up
        "lon": ORIGIN["lon"],
        "alt": ORIGIN["alt"] + 5.0,
        "velocity": [0.0, 0.0, 0.0],
    }
    m = parse_mission(data)
    assert np.allclose(m.drones[0].goal.position, ned, atol=1e-6)
    assert np.allclose(m.drones[1].start.position, [10.0, 0.0, -5.0], atol=1e-6)
    assert parse_mission(data) == m  # the file is not changed by reading it


def test_lat_lon_in_a_planar_mission_and_through_plan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = yaml.safe_load((ROOT / "examples" / "paper_ex1_two_drones.yaml").read_text())
    data["origin"] = dict(ORIGIN)
    north, east = data["drones"][0]["goal"]["position"]
    frame = FleetFrame(**{f"origin_{k}": v for k, v in ORIGIN.items()})
    lat, lon, _alt = frame.to_geodetic([north, east, 0.0])
    data["drones"][0]["goal"] = {"lat": float(lat), "lon": float(lon)}  # no alt: planar
    m = parse_mission(data)
    assert np.allclose(m.drones[0].goal.position, [north, east], atol=1e-6)
    path = tmp_path / "geo.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_mission(path) == m
    out = tmp_path / "geo.plan.json"
    assert cli.main(["plan", str(path), "-o", str(out), "-q"]) == 0
    assert cli.main(["check", str(out), "--mission", str(path)]) == 0


@pytest.mark.parametrize(
    ("start", "origin", "message"),
    [
        ({"lat": 47.4, "lon": 8.5, "alt": 490.0}, None, "needs the mission's origin"),
        ({"lat": 47.4, "lon": 8.5, "alt": 490.0, "position": [0, 0, 0]}, ORIGIN, "not both"),
        ({"lat": 47.4, "lon": 8.5}, ORIGIN, "missing alt"),
        ({"lat": 147.4, "lon": 8.5, "alt": 490.0}, ORIGIN, "out of range"),
        ({"lat": "north", "lon": 8.5, "alt": 490.0}, ORIGIN, "must be numbers"),
    ],
)
def test_bad_lat_lon_positions_are_refused_naming_the_drone(
    start: dict[str, Any], origin: dict[str, float] | None, message: str
) -> None:
    data = _data()
    if origin is None:
        del data["origin"]
    data["drones"][1]["start"] = start
    with pytest.raises(MissionError, match=message) as exc:
        parse_mission(data)
    assert "drones[d2].start" in str(exc.value)


def test_plan_picture_draws_the_geofence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``plan --plot`` draws the mission's geofence on the top view."""
    data = _data(geofence={"min": [-12.0, -12.0, -9.0], "max": [12.0, 12.0, 0.5]})
    path = tmp_path / "fenced.yaml"
    path.write_text(yaml.safe_dump(data))
    drawn: list[Any] = []
    real = plot.draw_geofence

    def spy(ax: Any, fence: Any) -> None:
        drawn.append(fence)
        real(ax, fence)
        if fence is not None:  # a dashed rectangle of the box, east right, north up
            (rect,) = [p for p in ax.patches if p.get_label() == "geofence"]
            assert rect.get_xy() == (-12.0, -12.0) and rect.get_width() == 24.0
            assert rect.get_linestyle() == "--"

    monkeypatch.setattr(plot, "draw_geofence", spy)
    png = tmp_path / "fenced.png"
    args = ["plan", str(path), "-o", str(tmp_path / "p.json"), "--plot", str(png), "-q"]
    assert cli.main(args) == 0
    assert png.stat().st_size > 0
    assert [list(f.max) for f in drawn] == [[12.0, 12.0, 0.5]]
