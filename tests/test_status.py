"""The live terminal status of ``gcs-bezier fly`` (:mod:`gcs_bezier.service.status`)."""

from __future__ import annotations

import asyncio
import io
import sys
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

import pytest
from rich.console import Console

from gcs_bezier.service.status import DroneRow, FleetStatus, StatusDisplay, render


def _status(
    min_separation: float | None = 0.42, note: str = "holding: d2 link lost"
) -> FleetStatus:
    return FleetStatus(
        mission="ex2",
        mission_time=5.0,
        plan_end=20.0,
        drones=[
            DroneRow(
                "d1", "ok", "OFFBOARD", True, "following", (1.234, -5.678, -2.46), 0.1234, 19.96
            ),
            DroneRow("d2", "lost 3.2 s", "AUTO.LOITER", True, "link lost", None, None, None),
            DroneRow("d3", "ok", "GUIDED", False, "arrived", (4.0, 4.0, -2.5), None, 20.0),
        ],
        min_separation=min_separation,
        safety_distance=0.5,
        note=note,
    )


def _cancelled_after(coro: Coroutine[Any, Any, Any], during: Callable[[], Awaitable[None]]) -> None:
    """Run ``coro`` as a task while ``during()`` runs; it must still be running, then end
    cancelled when cancelled. Bounded to 2 s."""

    async def main() -> None:
        task = asyncio.create_task(coro)
        await during()
        assert not task.done()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(asyncio.wait_for(main(), 2.0))


def _text(status: FleetStatus) -> str:
    console = Console(record=True, width=120, force_terminal=False)
    console.print(render(status))
    return console.export_text()


def _ansi_lines(status: FleetStatus) -> list[str]:
    console = Console(record=True, width=120, force_terminal=True, color_system="standard")
    console.print(render(status))
    return console.export_text(styles=True).splitlines()


def _row(text: str, drone: str) -> list[str]:
    """The cells of ``drone``'s table row."""
    (line,) = [ln for ln in text.splitlines() if ln.startswith(f"│ {drone} ")]
    return [c.strip() for c in line.strip("│").split("│")]


def _line(lines: list[str], needle: str) -> str:
    (line,) = [ln for ln in lines if needle in ln]
    return line


# ------------------------------------------------------------------------------- render


def test_render_rows_numbers_and_dashes() -> None:
    text = _text(_status())
    assert "ex2" in text
    assert _row(text, "d1") == [
        "d1",
        "ok",
        "OFFBOARD",
        "yes",
        "following",
        "1.2",
        "-5.7",
        "-2.5",
        "0.12",
        "20.0",
    ]
    assert _row(text, "d2") == ["d2", "lost 3.2 s", "AUTO.LOITER", "yes", "link lost"] + ["-"] * 5
    assert _row(text, "d3") == ["d3", "ok", "GUIDED", "no", "arrived", "4.0", "4.0", "-2.5"] + [
        "-",
        "20.0",
    ]


def test_render_progress_and_separation() -> None:
    text = _text(_status())
    assert "25%" in text
    assert "t 5.0 / 20.0 s" in text
    sep = _line(text.splitlines(), "min separation")
    assert "0.42 m < R = 0.5 m" in sep
    assert "holding: d2 link lost" in sep
    ok = _line(_text(_status(min_separation=0.8)).splitlines(), "min separation")
    assert "0.80 m >= R = 0.5 m" in ok


def test_render_before_clock_and_plan() -> None:
    s = _status(min_separation=None, note="")
    s.mission_time = None
    assert "t - / 20.0 s" in _text(s)
    assert "%" not in _text(s)
    s.plan_end = None
    text = _text(s)
    assert "no plan yet" in text
    assert "min separation - (R = 0.5 m)" in text


def test_render_colors() -> None:
    red, green = "\x1b[1;31m", "\x1b[32m"
    lines = _ansi_lines(_status())
    assert red in _line(lines, "min separation")
    assert red in _line(lines, "lost 3.2 s")  # the link and the stage of d2
    assert _line(lines, "lost 3.2 s").count(red) == 2
    assert green in _line(lines, "arrived")
    assert red not in _line(lines, "following")
    ok = _line(_ansi_lines(_status(min_separation=0.8)), "min separation")
    assert red not in ok and green in ok


def test_a_drone_taken_over_by_an_operator_is_red() -> None:
    red = "\x1b[1;31m"
    status = _status()
    status.drones[2] = DroneRow("d3", "ok", "POSCTL", True, "operator", None, None, None)
    assert red in _line(_ansi_lines(status), "operator")


# ------------------------------------------------------------------------------- plain


def test_plain_mode_prints_exactly_the_lines() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=False, width=120)
    calls = 0

    def snapshot() -> FleetStatus:
        nonlocal calls
        calls += 1
        return _status()

    display = StatusDisplay(snapshot, console=console, refresh_hz=20)
    assert display.live is False
    lines = ["fly: d1: [red]following[/red] [1] :smile:", "fly: mission clock started [x"]

    async def during() -> None:
        await asyncio.sleep(0.05)
        display.say(lines[0])
        await asyncio.sleep(0.2)
        display.say(lines[1])

    _cancelled_after(display.run(), during)
    assert out.getvalue() == lines[0] + "\n" + lines[1] + "\n"
    assert calls == 0


def test_live_none_follows_the_console() -> None:
    term = Console(file=io.StringIO(), force_terminal=True)
    assert StatusDisplay(_status, console=term).live is True
    assert StatusDisplay(_status, console=term, live=False).live is False
    pipe = Console(file=io.StringIO(), force_terminal=False)
    assert StatusDisplay(_status, console=pipe).live is False
    with pytest.raises(ValueError):
        StatusDisplay(_status, console=pipe, refresh_hz=0)


# ------------------------------------------------------------------------------- live


def test_live_refreshes_and_stops_cleanly() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=120)
    calls = 0

    def snapshot() -> FleetStatus:
        nonlocal calls
        calls += 1
        return _status(note=f"tick {calls}")

    display = StatusDisplay(snapshot, console=console, refresh_hz=10)
    assert display.live is True
    stdout = sys.stdout

    async def during() -> None:
        await asyncio.sleep(0.3)
        display.say("fly: event [1] [bold]x")
        await asyncio.sleep(0.3)

    _cancelled_after(display.run(), during)
    assert calls >= 2
    text = out.getvalue()
    assert "fly: event [1] [bold]x" in text
    assert "d1" in text and "OFFBOARD" in text
    assert f"tick {calls}" in text  # the final table, from the latest snapshot
    assert text.rstrip("\n").endswith("\x1b[?25h")  # cursor shown again: the Live stopped
    assert sys.stdout is stdout  # stdout redirection undone


def test_failing_snapshot_shows_error_and_keeps_going() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=120)
    calls = 0

    def snapshot() -> FleetStatus:
        nonlocal calls
        calls += 1
        if calls % 2 == 0:
            raise RuntimeError(f"telemetry gone {calls}")
        return _status()

    display = StatusDisplay(snapshot, console=console, refresh_hz=20)
    _cancelled_after(display.run(), lambda: asyncio.sleep(0.4))
    assert calls >= 4
    text = out.getvalue()
    assert "status error: RuntimeError: telemetry gone 2" in text
    assert "d1" in text  # the last good table is still shown with the error as its note


def test_first_snapshot_failing() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=120)
    calls = 0

    def snapshot() -> FleetStatus:
        nonlocal calls
        calls += 1
        if calls == 1:
            raise KeyError("no agents")
        return _status()

    async def main() -> None:
        async with StatusDisplay(snapshot, console=console, refresh_hz=20):
            await asyncio.sleep(0.3)

    asyncio.run(asyncio.wait_for(main(), 2.0))
    assert calls >= 3
    text = out.getvalue()
    assert "status error: KeyError: 'no agents'" in text
    assert "OFFBOARD" in text


def test_async_with_starts_and_stops() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=120)
    calls = 0

    def snapshot() -> FleetStatus:
        nonlocal calls
        calls += 1
        return _status()

    async def main() -> int:
        async with StatusDisplay(snapshot, console=console, refresh_hz=10) as display:
            await asyncio.sleep(0.35)
            display.say("fly: inside")
        seen = calls
        await asyncio.sleep(0.25)
        assert calls == seen  # no refresh after the block
        return seen

    assert asyncio.run(asyncio.wait_for(main(), 2.0)) >= 2
    text = out.getvalue()
    assert "fly: inside" in text
    assert text.rstrip("\n").endswith("\x1b[?25h")


def test_async_with_propagates_outer_cancel() -> None:
    console = Console(file=io.StringIO(), force_terminal=True, width=120)

    async def body() -> None:
        async with StatusDisplay(_status, console=console, refresh_hz=20):
            await asyncio.sleep(10)

    _cancelled_after(body(), lambda: asyncio.sleep(0.1))
