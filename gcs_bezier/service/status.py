"""The live terminal status of ``gcs-bezier fly``: one table row per drone, mission progress and
the measured separation, refreshed from a snapshot callable while the fleet flies.

:func:`render` turns a :class:`FleetStatus` into a rich renderable (pure, no I/O), in a narrow
layout when the full table would not fit (:func:`wide_width`; an 80-column terminal: every cell
whole, none cut with an ellipsis). :class:`StatusDisplay` shows it: in a terminal as a rich
``Live`` display with the event lines (:meth:`StatusDisplay.say`) printed above it; elsewhere (a
pipe, a file, a dumb terminal) as the plain event lines and, every few seconds while the mission
clock runs, a plain progress line (:func:`progress_line`). The snapshot is taken on the event
loop, never from a thread, and a failing snapshot only shows up in the note: the display never
stops the flight.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from rich import box
from rich.console import Console, Group, RenderableType
from rich.errors import LiveError
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

__all__ = [
    "DroneRow",
    "FleetStatus",
    "StatusDisplay",
    "progress_line",
    "render",
    "wide_width",
]

_WIDE_HEADERS: tuple[str, ...] = (
    "drone",
    "link",
    "mode",
    "armed",
    "stage",
    "x m",
    "y m",
    "z m",
    "track err m",
)
_WIDE_HEADERS += ("rate Hz",)

_DASH = "-"
#: a drone taken over by an operator is no longer commanded by the service: as loud as a loss
_RED_STAGES = frozenset({"lost", "link lost", "failed", "operator"})
_GREEN_STAGES = frozenset({"arrived", "done"})


@dataclass
class DroneRow:
    """One drone as the status table shows it."""

    id: str
    link: str  # "ok", or e.g. "lost 3.2 s"
    mode: str  # autopilot mode name as decoded, e.g. "OFFBOARD", "AUTO.LOITER", "GUIDED"
    armed: bool
    stage: str  # the service's stage name, e.g. "following", "arrived", "link lost"
    position: tuple[float, float, float] | None  # fleet frame NED m, None before telemetry
    tracking_error: float | None  # m, latest, None when not following
    setpoint_rate: float | None  # Hz actually sent, None before streaming


@dataclass
class FleetStatus:
    """The whole fleet at one instant (what the snapshot callable returns)."""

    mission: str
    mission_time: float | None  # s of plan time, None before the mission clock starts
    plan_end: float | None  # s, None before a plan exists
    drones: list[DroneRow]
    min_separation: float | None  # m, measured so far
    safety_distance: float  # R, m
    note: str = ""  # the latest event line, e.g. "holding: d2 link lost"


# ------------------------------------------------------------------------------- render


def _num(value: float | None, digits: int) -> str:
    return _DASH if value is None else f"{value:.{digits}f}"


def _link_cell(link: str) -> Text:
    if link == "ok":
        return Text(link, style="green")
    if link.startswith("lost"):
        return Text(link, style="bold red")
    return Text(link, style="yellow")


def _stage_cell(stage: str) -> Text:
    key = stage.strip().lower()
    if key in _RED_STAGES or key.startswith("lost"):
        return Text(stage, style="bold red")
    if key in _GREEN_STAGES:
        return Text(stage, style="green")
    return Text(stage)


def _narrow_table(status: FleetStatus) -> Table:
    """The drone table for a narrow terminal: no vertical rules, short headers, the link
    only when it is not ok (in the stage cell), text that wraps at spaces instead of being
    cut."""
    table = Table(
        title=f"mission {status.mission}", title_justify="left", box=box.SIMPLE_HEAD,
        show_edge=False, padding=(0, 1, 0, 0), pad_edge=False, expand=False,
    )  # fmt: skip
    stages = [_narrow_stage(d) for d in status.drones]
    words = [w for s in stages for w in s.plain.split()]
    for name, cells in (
        ("drone", [d.id for d in status.drones]),
        ("mode", [d.mode or _DASH for d in status.drones]),
        ("arm", ["yes"]),
    ):  # these never wrap: as wide as their longest cell
        table.add_column(name, no_wrap=True, min_width=max(map(len, [name, *cells])))
    table.add_column("stage", min_width=max(map(len, ["stage", *words])))  # wraps at spaces
    for name in ("x", "y", "z", "err", "Hz"):
        table.add_column(name, justify="right", no_wrap=True)
    for d, stage in zip(status.drones, stages, strict=True):
        pos = [_DASH] * 3 if d.position is None else [f"{v:.1f}" for v in d.position]
        table.add_row(
            Text(d.id),
            Text(d.mode or _DASH),
            Text("yes" if d.armed else "no", style="bold" if d.armed else ""),
            stage,
            *pos,
            _num(d.tracking_error, 2),
            _num(d.setpoint_rate, 0),
        )
    return table


def _narrow_stage(d: DroneRow) -> Text:
    """The stage cell of the narrow table, with the link when it is not ok."""
    if d.link == "ok":
        return _stage_cell(d.stage)
    if d.stage == "link lost" and d.link.startswith("lost"):
        return _stage_cell(f"link {d.link}")
    stage = _stage_cell(d.stage)
    stage.append(" (link ")
    stage.append_text(_link_cell(d.link))
    stage.append(")")
    return stage


def _drone_table(status: FleetStatus) -> Table:
    table = Table(title=f"mission {status.mission}", title_justify="left", expand=False)
    table.add_column("drone", no_wrap=True)
    table.add_column("link", no_wrap=True)
    table.add_column("mode", no_wrap=True)
    table.add_column("armed", no_wrap=True)
    table.add_column("stage", no_wrap=True)
    for axis in ("x", "y", "z"):
        table.add_column(f"{axis} m", justify="right", no_wrap=True)
    table.add_column("track err m", justify="right", no_wrap=True)
    table.add_column("rate Hz", justify="right", no_wrap=True)
    for d in status.drones:
        pos = [_DASH] * 3 if d.position is None else [f"{v:.1f}" for v in d.position]
        table.add_row(
            Text(d.id),
            _link_cell(d.link),
            Text(d.mode or _DASH),
            Text("yes" if d.armed else "no", style="bold" if d.armed else ""),
            _stage_cell(d.stage),
            *pos,
            _num(d.tracking_error, 2),
            _num(d.setpoint_rate, 1),
        )
    return table


def _progress(status: FleetStatus) -> tuple[float, str] | None:
    """The share of the plan flown and its label; None without a plan."""
    end, t = status.plan_end, status.mission_time
    if end is None:
        return None
    if t is None:
        return 0.0, f"t - / {end:.1f} s (clock not started)"
    fraction = 1.0 if end <= 0 else t / end
    fraction = min(1.0, max(0.0, fraction)) if math.isfinite(fraction) else 0.0
    return fraction, f"t {t:.1f} / {end:.1f} s {fraction * 100:.0f}%"


def _progress_line(status: FleetStatus, bar: int = 40) -> RenderableType:
    progress = _progress(status)
    if progress is None:
        return Text("plan: - (no plan yet)")
    fraction, label = progress
    grid = Table.grid(padding=(0, 1))
    grid.add_column(no_wrap=True)
    grid.add_column(width=bar, no_wrap=True)
    grid.add_column(no_wrap=True)
    grid.add_row("plan", ProgressBar(total=100.0, completed=fraction * 100.0, width=bar), label)
    return grid


def progress_line(status: FleetStatus) -> str | None:
    """One plain line of progress (for output that is not a terminal): plan time, the
    measured separation against R and each drone's stage and tracking error; None before
    the mission clock starts."""
    progress = _progress(status)
    if progress is None or status.mission_time is None:
        return None
    r, sep = status.safety_distance, status.min_separation
    sep_text = "-" if sep is None else f"{sep:.2f} m" + (" < R" if sep < r else "")
    drones = []
    for d in status.drones:
        err = "" if d.tracking_error is None else f" {d.tracking_error:.2f} m"
        link = "" if d.link == "ok" else f" (link {d.link})"
        drones.append(f"{d.id} {d.stage}{err}{link}")
    return f"progress: {progress[1]}, min separation {sep_text} (R = {r:g} m); " + ", ".join(drones)


def _separation_line(status: FleetStatus) -> Text:
    r = status.safety_distance
    line = Text("min separation ")
    sep = status.min_separation
    if sep is None:
        line.append(f"- (R = {r:g} m)")
    elif sep < r:
        line.append(f"{sep:.2f} m < R = {r:g} m", style="bold red")
    else:
        line.append(f"{sep:.2f} m >= R = {r:g} m", style="green")
    if status.note:
        line.append("   ")
        line.append(status.note)
    return line


def wide_width(status: FleetStatus) -> int:
    """Columns the full table needs to show every cell whole (borders and padding included)."""
    widths = [len(h) for h in _WIDE_HEADERS]
    for d in status.drones:
        pos = [_DASH] * 3 if d.position is None else [f"{v:.1f}" for v in d.position]
        cells = [d.id, d.link, d.mode or _DASH, "yes", d.stage, *pos]
        cells += [_num(d.tracking_error, 2), _num(d.setpoint_rate, 1)]
        widths = [max(w, len(c)) for w, c in zip(widths, cells, strict=True)]
    return sum(widths) + 3 * len(widths) + 1


def render(status: FleetStatus, width: int | None = None) -> RenderableType:
    """The status as a rich renderable: the drone table, the plan progress bar and a line
    with the minimum separation against R and the latest note; the narrow layout for a
    ``width`` narrower than the full table needs (:func:`wide_width`). Pure: no I/O."""
    if width is not None and width < wide_width(status):
        return Group(
            _narrow_table(status), _progress_line(status, bar=20), _separation_line(status)
        )
    return Group(_drone_table(status), _progress_line(status), _separation_line(status))


# ------------------------------------------------------------------------------- display


class StatusDisplay:
    """Shows ``snapshot()`` live in a terminal, or only the event lines elsewhere.

    ``live=None`` chooses a rich ``Live`` display iff the console is a (non-dumb) terminal;
    otherwise a :func:`progress_line` every ``progress_every`` wall seconds while the mission
    clock runs (None: none). Use :meth:`run` as a task, or ``async with StatusDisplay(...)``.
    """

    def __init__(
        self,
        snapshot: Callable[[], FleetStatus],
        *,
        console: Console | None = None,
        refresh_hz: float = 4.0,
        live: bool | None = None,
        progress_every: float | None = 5.0,
    ) -> None:
        if not (refresh_hz > 0 and math.isfinite(refresh_hz)):
            raise ValueError(f"refresh rate must be > 0 Hz, got {refresh_hz}")
        if progress_every is not None and not (
            progress_every > 0 and math.isfinite(progress_every)
        ):
            raise ValueError(f"progress interval must be > 0 s, got {progress_every}")
        self.progress_every = progress_every
        self.snapshot = snapshot
        self.console = console if console is not None else Console()
        self.refresh_hz = refresh_hz
        if live is None:
            live = self.console.is_terminal and not self.console.is_dumb_terminal
        self.live: bool = live
        self._live: Live | None = None
        self._last: FleetStatus | None = None
        self._task: asyncio.Task[None] | None = None

    # -- output ------------------------------------------------------------------------------
    def say(self, line: str) -> None:
        """One event line, exactly as given (no markup): above the live table, or plain."""
        if self.live:
            target = self._live.console if self._live is not None else self.console
            target.print(Text(line), highlight=False, emoji=False, soft_wrap=True)
        else:
            file = self.console.file
            file.write(line + "\n")
            file.flush()

    def _renderable(self) -> RenderableType:
        """render(snapshot()); a failing snapshot shows its error in the note instead."""
        width = self.console.width
        try:
            status = self.snapshot()
            out = render(status, width)
        except Exception as exc:  # the display must never stop the flight
            note = f"status error: {type(exc).__name__}: {exc}"
            if self._last is None:
                return Text(note, style="bold red")
            return render(dataclasses.replace(self._last, note=note), width)
        self._last = status
        return out

    # -- run ---------------------------------------------------------------------------------
    async def run(self) -> None:
        """Until cancelled: refresh the live table at ``refresh_hz`` (live mode) or just wait
        (plain mode: a progress line now and then). On cancellation the final table stays on
        screen; re-raises."""
        if not self.live:
            await self._plain_progress()
            return
        live = Live(
            self._renderable(),
            console=self.console,
            auto_refresh=False,  # refreshed here, on the event loop: snapshot() is not threadsafe
            transient=False,
        )
        try:
            live.start(refresh=True)
        except LiveError:  # another Live on this console (rich < 14): event lines only
            self.live = False
            await self._plain_progress()
            return
        self._live = live
        period = 1.0 / self.refresh_hz
        try:
            while True:
                await asyncio.sleep(period)
                live.update(self._renderable(), refresh=True)
        finally:
            try:
                live.update(self._renderable())
            finally:
                self._live = None
                live.stop()  # final refresh, cursor back; the table stays on screen

    async def _plain_progress(self) -> None:
        """Until cancelled: a plain progress line every ``progress_every`` seconds while the
        mission clock runs (the same line is not repeated; a failing snapshot says nothing)."""
        if self.progress_every is None:
            await asyncio.Event().wait()
            return
        last = None
        while True:
            await asyncio.sleep(self.progress_every)
            try:
                line = progress_line(self.snapshot())
            except Exception:  # the display must never stop the flight
                continue
            if line is not None and line != last:
                self.say(line)
                last = line

    async def __aenter__(self) -> Self:
        self._task = asyncio.create_task(self.run(), name="status display")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        task, self._task = self._task, None
        if task is None:
            return
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            current = asyncio.current_task()
            if current is not None and current.cancelling():
                raise  # we are being cancelled ourselves
        except Exception:
            if exc is None:
                raise  # the display broke; the body's own exception takes precedence
