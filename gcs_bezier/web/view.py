"""The live view of one flight in a browser (``fly --http HOST:PORT``): a page, a JSON status,
the plan, and a stream of status snapshots and event lines, served from the service's own
event loop by :mod:`.server`.

Routes: ``GET /`` the page (``index.html``, package data), ``/status.json`` the status (what
the terminal table shows: :meth:`FlightService.snapshot`, plus e, the separation now and the
abort), ``/scene.json`` what the page draws once per plan (fence, obstacles, the planned paths
sampled), ``/plan.json`` the plan (``Plan.to_dict``), ``/history.json`` the event lines and a
point of history per status so far, ``/events`` Server-Sent Events (``hello``
with the history so far, ``status`` at ``rate_hz``, ``line`` per event line, ``end``).
``POST /hold`` and ``/land`` only with ``control``: the operator's stop, as Ctrl-C
(:meth:`FlightService.request_stop`); 403 otherwise.

Bound to loopback, a request must name this machine in its ``Host`` (a web page elsewhere
cannot reach the view through DNS rebinding); a POST must carry ``X-GCS-Bezier: control``
(a form on another site cannot send it) and an ``Origin``, if any, of this view."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import AsyncIterator
from importlib import resources
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..mission import Mission
from ..plan import Plan
from ..service.config import FlightConfig, FlightError, Outcome, Say
from ..service.status import FleetStatus
from .server import EventStream, HttpServer, Request, Response, is_loopback, json_response
from .server import parse_address as parse_address

if TYPE_CHECKING:
    from ..service.context import FlightContext

__all__ = ["CONTROL_HEADER", "LiveView", "finite", "serving", "tee"]

CONTROL_HEADER = "x-gcs-bezier"  # value "control": the page's POSTs carry it
PATH_SAMPLES = 160  # points per drone of a planned path in the scene
HELLO_POINTS = 600  # points of history a page gets when it connects
_PREFIX = "fly: "


class Flight(Protocol):
    """What the view reads of the flight service (:class:`~gcs_bezier.service.FlightService`)."""

    ctx: FlightContext

    @property
    def plan(self) -> Plan | None: ...
    @property
    def mission(self) -> Mission: ...
    @property
    def mission_start(self) -> float: ...
    @property
    def tracking_tolerance(self) -> float | None: ...
    def snapshot(self) -> FleetStatus: ...
    def say(self, line: str) -> None: ...
    def request_stop(self, reason: str, land: bool = False) -> None: ...


def finite(value: Any) -> Any:
    """``value`` with every non-finite float as None and numpy values as Python's (JSON)."""
    if isinstance(value, dict):
        return {str(k): finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite(value.tolist())
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    return value


def _separation_now(status: FleetStatus) -> float | None:
    """The smallest distance between two drones' latest positions (None: fewer than two)."""
    pos = [d.position for d in status.drones if d.position is not None]
    if len(pos) < 2:
        return None
    p = np.asarray(pos, dtype=float)
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    return float(dist[np.triu_indices(len(p), 1)].min())


class LiveView:
    """The browser view of one flight: :meth:`attach` the service, ``async with`` serves it."""

    def __init__(self, host: str, port: int, control: bool = False, rate_hz: float = 5.0) -> None:
        self.host, self.control, self.rate_hz = host, control, rate_hz
        self.loopback = is_loopback(host)
        self._http = HttpServer(self.handle, host, port)
        self._page = resources.files(__package__).joinpath("index.html").read_bytes()
        self._service: Flight | None = None
        self._streams: list[EventStream] = []
        self._events: deque[dict[str, Any]] = deque(maxlen=500)
        self._history: deque[dict[str, Any]] = deque(maxlen=3000)  # 10 min at 5 Hz
        self._t0 = time.monotonic()
        self._ticker: asyncio.Task[None] | None = None
        self._scene: tuple[int, int, dict[str, Any]] | None = None  # (plan id, mission id, scene)
        self._rev = 0

    @classmethod
    def from_config(cls, config: FlightConfig | None) -> LiveView | None:
        """The view ``config.http`` asks for (None without); a ValueError for a bad address."""
        if config is None or not config.http:
            return None
        host, port = parse_address(config.http)
        return cls(host, port, control=config.http_control)

    @property
    def port(self) -> int:
        return self._http.port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # -- wiring ------------------------------------------------------------------------------
    def attach(self, service: Flight) -> None:
        """The flight shown (and held or landed with ``control``)."""
        self._service = service

    def tee(self, say: Say | None) -> Say:
        """A printer that gives every line to ``say`` (None: print) and to the view."""

        def both(line: str) -> None:
            if say is None:
                print(line, flush=True)
            else:
                say(line)
            self.event(line)

        return both

    def event(self, line: str) -> None:
        """One event line, to the page's list and every stream."""
        text = line.removeprefix(_PREFIX)
        item = {"t": round(time.monotonic() - self._t0, 2), "text": text}
        self._events.append(item)
        self._broadcast("line", json.dumps(item))

    async def start(self) -> None:
        """Listen; a FlightError (not ready: nothing connected yet) if the address is taken."""
        try:
            await self._http.start()
        except OSError as exc:
            raise FlightError(
                Outcome.NOT_READY, f"--http {self.host}:{self._http.port}: {exc.strerror or exc}"
            ) from None
        self._ticker = asyncio.create_task(self._tick(), name="live view")

    async def close(self) -> None:
        """Tell the pages the flight is over, then stop serving."""
        if self._ticker is not None:
            self._ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._ticker
        with contextlib.suppress(Exception):
            self._broadcast("status", json.dumps(self.status()))
        self._broadcast("end", json.dumps({"text": "the flight service stopped"}))
        for stream in self._streams:
            stream.close()
        await self._http.close()

    # -- data --------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """The status JSON: the terminal table's snapshot and what the page adds to it."""
        service = self._service
        if service is None:
            return {"drones": [], "control": self.control, "t": self._now()}
        snap = service.snapshot()
        ctx = service.ctx
        out = dataclasses.asdict(snap)
        out.update(
            t=self._now(),
            control=self.control,
            tracking_tolerance=service.tracking_tolerance,
            mission_start=service.mission_start,
            separation_now=_separation_now(snap),
            aborted=ctx.abort_reason if ctx.aborted else None,
            plan_rev=self._scene_rev(service),
        )
        return finite(out)

    def scene(self) -> dict[str, Any]:
        """What the page draws until the plan changes: fence, obstacles, starts, goals and the
        planned paths (fleet frame NED, :data:`PATH_SAMPLES` points each); cached per plan."""
        service = self._service
        if service is None:
            return {"rev": 0, "drones": [], "obstacles": [], "fence": None}
        self._scene_rev(service)
        assert self._scene is not None
        return self._scene[2]

    def _scene_rev(self, service: Flight) -> int:
        plan, mission = service.plan, service.mission
        key = (id(plan), id(mission))
        if self._scene is None or self._scene[:2] != key:
            self._rev += 1
            self._scene = (*key, _scene(mission, plan, service, self._rev))
        return self._rev

    def _now(self) -> float:
        return round(time.monotonic() - self._t0, 3)

    # -- streaming ---------------------------------------------------------------------------
    async def _tick(self) -> None:
        """Every 1 / ``rate_hz`` s: a status to every stream and a point of history."""
        period = 1.0 / self.rate_hz
        while True:
            await asyncio.sleep(period)
            if self._service is None:
                continue
            try:
                status = self.status()
            except Exception:  # the view must never stop the flight
                continue
            self._remember(status)
            if self._streams:
                self._broadcast("status", json.dumps(status, allow_nan=False))

    def _remember(self, status: dict[str, Any]) -> None:
        """One point of history (separation, tracking errors, positions) when there is one."""
        pos = {
            d["id"]: [round(v, 3) for v in d["position"]]
            for d in status["drones"]
            if d["position"] is not None
        }
        if not pos:
            return
        errors = {d["id"]: d["tracking_error"] for d in status["drones"]}
        point = {"t": status["t"], "sep": status["separation_now"], "err": errors, "pos": pos}
        self._history.append(point)

    def _broadcast(self, event: str, payload: str) -> None:
        self._streams = [s for s in self._streams if not s.closed]
        for stream in self._streams:
            stream.send(event, payload)

    @property
    def clients(self) -> int:
        """Pages streaming now."""
        return sum(not s.closed for s in self._streams)

    def hello(self) -> dict[str, Any]:
        """What a page gets first: control on or off, the event lines and the history so far
        (at most :data:`HELLO_POINTS` points of it, evenly spread: cheap to encode)."""
        step = max(1, math.ceil(len(self._history) / HELLO_POINTS))
        history = list(self._history)[::-1][::step][::-1]  # the latest point always in
        return {"control": self.control, "events": list(self._events), "history": history}

    def _open_stream(self) -> EventStream:
        stream = EventStream()
        stream.send("hello", json.dumps(finite(self.hello()), allow_nan=False))
        self._streams.append(stream)
        return stream

    # -- requests ----------------------------------------------------------------------------
    async def handle(self, request: Request) -> Response | EventStream:
        """Route one request."""
        refused = self._refused(request)
        if refused is not None:
            return refused
        if request.method == "POST" and request.path in ("/hold", "/land"):
            return self._control(request)
        if request.method != "GET":
            return Response(405, b"method not allowed\n", headers={"Allow": "GET"})
        path = request.path
        if path in ("/", "/index.html"):
            return Response(200, self._page, "text/html; charset=utf-8")
        if path == "/status.json":
            return json_response(self.status())
        if path == "/scene.json":
            return json_response(self.scene())
        if path == "/plan.json":
            plan = self._service.plan if self._service is not None else None
            if plan is None:
                return json_response({"error": "no plan yet"}, 404)
            return json_response(finite(plan.to_dict()))
        if path == "/history.json":
            return json_response(finite(self.hello()))
        if path == "/events":
            return self._open_stream()
        return Response(404, b"not found\n")

    def _refused(self, request: Request) -> Response | None:
        """A request that names another host (bound to loopback) or lacks a Host."""
        host = request.headers.get("host")
        if host is None:
            return Response(400, b"no Host header\n")
        if not self.loopback:
            return None
        names = {self.host, "localhost", "127.0.0.1", "[::1]", f"[{self.host}]"}
        if host not in {f"{n}:{self.port}" for n in names}:
            return Response(403, b"this view answers to this machine only\n")
        return None

    def _control(self, request: Request) -> Response:
        """``POST /hold`` or ``/land``: the operator's stop (the fleet holds, then stays or
        lands), only with control on, from the page itself."""
        action = request.path.strip("/")
        if not self.control:
            return json_response(
                {"error": "control is off: start the service with --http-control"}, 403
            )
        origin = request.headers.get("origin")
        mine = f"http://{request.headers.get('host')}"
        if request.headers.get(CONTROL_HEADER) != "control" or origin not in (None, mine):
            return json_response({"error": "refused: not from the live view's page"}, 403)
        service = self._service
        if service is None:
            return json_response({"error": "no flight"}, 409)
        already = service.ctx.abort_reason if service.ctx.aborted else None
        what = "lands the fleet" if action == "land" else "holds the fleet"
        service.request_stop(f"browser: the operator {what}", land=action == "land")
        detail = "the fleet holds" + (", then lands" if action == "land" else "")
        if already:
            detail = f"already stopped ({already}); " + detail
        return json_response({"ok": True, "action": action, "detail": detail}, 202)


def _scene(mission: Mission, plan: Plan | None, service: Flight, rev: int) -> dict[str, Any]:
    """The scene of ``mission`` and ``plan`` (see :meth:`LiveView.scene`)."""
    fence = mission.geofence
    paths: dict[str, list[list[float]]] = {}
    if plan is not None:
        for tr in plan.trajectories:
            ts = np.linspace(tr.t_start, tr.t_end, PATH_SAMPLES)
            p = np.asarray(tr.position(ts), dtype=float)
            if p.shape[1] < 3:
                p = np.pad(p, ((0, 0), (0, 3 - p.shape[1])))
            paths[tr.id] = np.round(p, 3).tolist()
    r = float(mission.limits.safety_distance)
    e = service.tracking_tolerance
    return finite(
        {
            "rev": rev,
            "mission": mission.name,
            "safety_distance": r,
            "tracking_tolerance": e,
            "certified_separation": None if e is None else r + 2 * e,
            "fence": None if fence is None else {"min": fence.min, "max": fence.max},
            "obstacles": [o.model_dump(mode="json") for o in mission.obstacles],
            "drones": [
                {
                    "id": d.id,
                    "start": d.start.position,
                    "goal": d.goal.position,
                    "path": paths.get(d.id, []),
                }
                for d in mission.drones
            ],
            "t_end": None if plan is None else plan.t_end,
            "mission_start": service.mission_start,
        }
    )


@contextlib.asynccontextmanager
async def serving(view: LiveView | None, service: Flight) -> AsyncIterator[None]:
    """Serve ``view`` of ``service`` while the body runs (nothing without a view); says its
    address, and warns when it is reachable from other machines."""
    if view is None:
        yield
        return
    view.attach(service)
    await view.start()
    try:
        control = "on: hold all / land all" if view.control else "off (--http-control)"
        service.say(f"live view: {view.url} (control {control})")
        if not view.loopback:
            service.say(
                f"WARNING: the live view listens on {view.host}, not only on this machine: "
                "whoever reaches it sees the flight"
                + (" and can hold or land the fleet" if view.control else "")
            )
        yield
    finally:
        await view.close()


def tee(view: LiveView | None, say: Say | None) -> Say | None:
    """``say`` (None: the service prints), with the view also getting every line."""
    return say if view is None else view.tee(say)
