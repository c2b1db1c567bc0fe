"""What ``gcs-bezier fly`` shows while it flies: the live table whole at 80 columns (the narrow
layout), and plain progress lines when the output is not a terminal."""

from __future__ import annotations

import asyncio
import io

import pytest
from rich.console import Console

from gcs_bezier.service.status import (
    DroneRow,
    FleetStatus,
    StatusDisplay,
    progress_line,
    render,
    wide_width,
)

ROWS = [
    DroneRow(
        "d1", "ok", "OFFBOARD", True, "streaming start hold", (-12.3, -85.7, -12.5), 0.12, 20.0
    ),
    DroneRow("d2", "lost 13.2 s", "AUTO.LOITER", True, "link lost", None, None, None),
    DroneRow("d3", "waiting", "AUTO.LOITER", False, "connecting", None, None, None),
    DroneRow("walker_04", "ok", "GUIDED", True, "settling at goal", (104.0, 4.0, -2.5), None, 19.9),
    DroneRow(
        "d5", "ok", "AUTO.RTL", True, "returning to launch", (-1234.5, 250.0, -30.0), None, None
    ),
]


def _status(mission_time: float | None = 5.0) -> FleetStatus:
    return FleetStatus(
        mission="paper_ex2_five_drones",
        mission_time=mission_time,
        plan_end=20.0,
        drones=ROWS,
        min_separation=2.42,
        safety_distance=2.0,
        note="holding: d2 link lost",
    )


def _text(status: FleetStatus, width: int) -> str:
    console = Console(record=True, width=width, force_terminal=False)
    console.print(render(status, width))
    return console.export_text()


@pytest.mark.parametrize("mission_time", [5.0, None])
def test_the_table_fits_80_columns_with_no_cell_cut(mission_time: float | None) -> None:
    text = _text(_status(mission_time), 80)
    lines = text.splitlines()
    assert max(len(line.rstrip()) for line in lines) <= 80
    assert "…" not in text  # rich's ellipsis: a cut cell
    for d in ROWS:  # every cell whole: ids, modes and numbers on one line, stage words intact
        row = next(line for line in lines if line.startswith(d.id + " "))
        assert d.mode in row
        assert ("yes" if d.armed else "no") in row.split()
        for v in d.position or ():
            assert f"{v:.1f}" in row
        for word in d.stage.split():
            assert any(word in line.split() for line in lines), word
    assert "13.2" in text and "waiting" in text  # the links that are not ok
    assert "t 5.0 / 20.0 s 25%" in text if mission_time else "clock not started" in text


def test_the_wide_layout_is_kept_on_a_wide_terminal() -> None:
    text = _text(_status(), wide_width(_status()))
    assert "track err m" in text and "rate Hz" in text  # the full table's headers
    assert "…" not in text
    narrow = _text(_status(), 80)
    assert "track err m" not in narrow and "err" in narrow


def test_progress_line_says_time_separation_and_stages() -> None:
    line = progress_line(_status())
    assert line is not None
    assert line.startswith("progress: t 5.0 / 20.0 s 25%")
    assert "min separation 2.42 m (R = 2 m)" in line
    assert "d1 streaming start hold 0.12 m" in line and "d2 link lost (link lost 13.2 s)" in line
    assert progress_line(_status(None)) is None  # nothing to say before the clock starts
    low = FleetStatus("m", 1.0, 2.0, ROWS[:1], 0.5, 2.0)
    assert "0.50 m < R" in (progress_line(low) or "")


def test_plain_output_gets_progress_lines_while_the_clock_runs() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=False, width=80)
    clock: list[float | None] = [None]
    display = StatusDisplay(lambda: _status(clock[0]), console=console, progress_every=0.01)
    assert display.live is False

    async def main() -> None:
        task = asyncio.create_task(display.run())
        await asyncio.sleep(0.05)
        assert "progress:" not in out.getvalue()  # the clock has not started
        clock[0] = 5.0
        while "progress:" not in out.getvalue():
            await asyncio.sleep(0.01)
        clock[0] = 10.0
        while "t 10.0 / 20.0 s 50%" not in out.getvalue():
            await asyncio.sleep(0.01)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(asyncio.wait_for(main(), 5.0))
    lines = out.getvalue().splitlines()
    assert all(line.startswith("progress: ") for line in lines)
    assert len(lines) == len(set(lines))  # the same line is not repeated
    assert "\x1b" not in out.getvalue()  # plain text: no terminal codes


def test_no_progress_lines_when_turned_off() -> None:
    with pytest.raises(ValueError, match="progress interval"):
        StatusDisplay(_status, progress_every=0)
    display = StatusDisplay(_status, console=Console(file=io.StringIO()), progress_every=None)
    assert display.progress_every is None
