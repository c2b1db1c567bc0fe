"""The live view in a browser (``fly --http``, gcs_bezier/web): the routes and their refusals
against a stand-in flight, then real mock flights on loopback (status near the mock's ground
truth, the event stream, hold all and land all from the page) and, when Debian's chromium is
installed, the page rendered by a real headless browser with a screenshot kept."""

from __future__ import annotations

import asyncio
import json
import math
import shutil
from collections.abc import Coroutine
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import cli
from gcs_bezier.mission import Mission, parse_mission
from gcs_bezier.plan import Plan
from gcs_bezier.service import FlightConfig, FlightService, Outcome, Stage, fly_mission
from gcs_bezier.service.status import DroneRow, FleetStatus
from gcs_bezier.web import CONTROL_HEADER, LiveView, finite, is_loopback, parse_address, serving
from gcs_bezier.web.view import PATH_SAMPLES
from sitl_mock import MockFleet, free_port_block

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper_ex2_five_drones.yaml"
SPEED = 5.0
FAST = dict(estimate_delay=0.2, spool_up=0.2, spawn="grid:5")
ORIGIN = (47.397742, 8.545594, 488.0)
CONTROL = {CONTROL_HEADER: "control"}
STAGES = {s.value for s in Stage}
WATCH = 3.0  # sim s of ground truth watched after a hold


def run(coro: Coroutine[Any, Any, Any], timeout: float = 60.0) -> Any:
    """Run a test coroutine with a hard bound on its duration."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


def example_data(port: int, n: int) -> dict[str, Any]:
    """The five-drone example cut to ``n`` drones, linked to the mock on ``port + i``."""
    data = yaml.safe_load(EXAMPLE.read_text())
    data["drones"] = data["drones"][:n]
    data["origin"] = dict(zip(("lat", "lon", "alt"), ORIGIN, strict=True))
    data["limits"]["tracking_tolerance"] = 1.0  # sped up on a shared machine (see test_fly)
    for i, d in enumerate(data["drones"]):
        d["link"] = f"udpin://127.0.0.1:{port + i}"
        d["system_id"] = i + 1
    return data


def config(**kw: Any) -> FlightConfig:
    kw.setdefault("clamp_limits", True)
    return FlightConfig(speed_factor=SPEED, connect_timeout=5.0, **kw)


# ------------------------------------------------------------------------------- a client


@dataclass
class Reply:
    status: int
    headers: dict[str, str]
    body: bytes

    def json(self) -> Any:
        return json.loads(self.body)


async def http(
    url: str, method: str = "GET", headers: dict[str, str] | None = None, body: bytes = b""
) -> Reply:
    """One request to the view at ``url`` (http://HOST:PORT/path) over a plain socket."""
    hostport, _, path = url.removeprefix("http://").partition("/")
    host, _, port = hostport.rpartition(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    head = {"Host": hostport, "Content-Length": str(len(body))} | (headers or {})
    lines = [f"{method} /{path} HTTP/1.1", *(f"{k}: {v}" for k, v in head.items())]
    writer.write(("\r\n".join(lines) + "\r\n\r\n").encode() + body)
    raw = await asyncio.wait_for(reader.read(), 10.0)
    writer.close()
    top, _, payload = raw.partition(b"\r\n\r\n")
    status_line, *header_lines = top.decode("latin-1").split("\r\n")
    parsed = dict(h.split(": ", 1) for h in header_lines)
    return Reply(int(status_line.split()[1]), {k.lower(): v for k, v in parsed.items()}, payload)


async def sse(url: str, count: int) -> list[tuple[str, Any]]:
    """The first ``count`` events of the stream at ``url`` as (event, data)."""
    hostport, _, path = url.removeprefix("http://").partition("/")
    host, _, port = hostport.rpartition(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\n\r\n".encode())
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10.0)
    assert b"200 OK" in head and b"text/event-stream" in head
    events: list[tuple[str, Any]] = []
    name = ""
    while len(events) < count:
        line = (await asyncio.wait_for(reader.readline(), 10.0)).decode().rstrip("\n")
        if line.startswith("event: "):
            name = line[7:]
        elif line.startswith("data: "):
            events.append((name, json.loads(line[6:])))
    writer.close()
    return events


# ------------------------------------------------------------------------------- addresses


def test_addresses_default_to_loopback_and_refuse_host_names() -> None:
    assert parse_address("8080") == ("127.0.0.1", 8080)
    assert parse_address("localhost:9000") == ("127.0.0.1", 9000)
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("[::1]:8080") == ("::1", 8080)
    assert is_loopback("::1") and is_loopback("127.0.0.1")
    host, port = parse_address("0.0.0.0:8080")  # given explicitly: allowed (and warned about)
    assert (host, port) == ("0.0.0.0", 8080) and not is_loopback(host)
    for bad in ("example.com:8080", "127.0.0.1:99999", "127.0.0.1:http", ""):
        with pytest.raises(ValueError):
            parse_address(bad)


def test_cli_refuses_a_bad_address_and_control_without_http(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(example_data(free_port_block(1), 1)))
    assert cli.main(["fly", str(mission), "--http", "gcs.example:8080"]) == cli.EXIT_USAGE
    assert "give an IP address" in capsys.readouterr().err
    assert cli.main(["fly", str(mission), "--http-control"]) == cli.EXIT_USAGE
    assert "--http-control needs --http" in capsys.readouterr().err
    assert cli.main(["demo", "--http-control"]) == cli.EXIT_USAGE


def test_the_page_fetches_nothing_from_elsewhere() -> None:
    page = resources.files("gcs_bezier.web").joinpath("index.html").read_text()
    for needle in ("<script src", "<link", "@import", "https://", "url("):
        assert needle not in page, needle
    # the one http:// is the SVG namespace (a name, never fetched)
    assert page.count("http://") == 1 and "http://www.w3.org/2000/svg" in page


def test_finite_makes_json_of_numpy_and_infinities() -> None:
    data = finite({"a": math.inf, "b": [np.float64(1.5), np.nan], "c": np.arange(2), 1: True})
    assert data == {"a": None, "b": [1.5, None], "c": [0, 1], "1": True}
    json.dumps(data, allow_nan=False)


def test_a_page_connecting_late_gets_the_history_thinned_with_the_latest_point() -> None:
    view = LiveView("127.0.0.1", 0)
    for i in range(1500):
        status = {"t": float(i), "separation_now": 3.0, "drones": []}
        status["drones"] = [{"id": "d1", "tracking_error": 0.1, "position": [i, 0.0, -2.0]}]
        view._remember(status)
    history = view.hello()["history"]
    assert 300 <= len(history) <= 600
    assert history[-1]["t"] == 1499.0 and history[-1]["pos"] == {"d1": [1499, 0.0, -2.0]}
    assert [h["t"] for h in history] == sorted(h["t"] for h in history)


# ------------------------------------------------------------------------------- routes


@dataclass
class StandIn:
    """A flight for the view without vehicles: a fixed snapshot; stops are recorded."""

    mission: Mission
    plan: Plan | None = None
    mission_start: float = 0.0
    tracking_tolerance: float | None = 0.5
    stops: list[tuple[str, bool]] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)
    ctx: Any = field(default_factory=lambda: SimpleNamespace(aborted=False, abort_reason=""))

    def snapshot(self) -> FleetStatus:
        rows = [
            DroneRow("d1", "ok", "OFFBOARD", True, "following", (1.0, 2.0, -3.0), 0.2, 20.0),
            DroneRow("d2", "lost 3.1 s", "-", False, "link lost", None, None, None),
        ]
        return FleetStatus("stand-in", 1.0, 10.0, rows, math.inf, 2.0, "note")

    def say(self, line: str) -> None:
        self.lines.append(line)

    def request_stop(self, reason: str, land: bool = False) -> None:
        self.stops.append((reason, land))


async def _served(control: bool) -> tuple[LiveView, StandIn]:
    mission = parse_mission(example_data(free_port_block(2), 2))
    view = LiveView("127.0.0.1", 0, control=control, rate_hz=20.0)
    stand_in = StandIn(mission)
    view.attach(stand_in)
    await view.start()
    return view, stand_in


def test_routes_without_control() -> None:
    async def main() -> None:
        view, stand_in = await _served(control=False)
        base = view.url
        try:
            page = await http(base)
            assert page.status == 200 and page.headers["content-type"].startswith("text/html")
            assert b"control is off" in page.body
            status = (await http(base + "status.json")).json()
            assert [d["id"] for d in status["drones"]] == ["d1", "d2"]
            assert status["min_separation"] is None  # inf is no JSON: null
            assert status["drones"][0]["position"] == [1.0, 2.0, -3.0]
            assert status["separation_now"] is None and status["control"] is False
            scene = (await http(base + "scene.json")).json()
            assert [d["id"] for d in scene["drones"]] == ["d1", "d2"]
            assert scene["drones"][0]["path"] == []  # no plan yet
            assert (await http(base + "plan.json")).status == 404
            for action in ("hold", "land"):
                refused = await http(base + action, "POST", CONTROL)
                assert refused.status == 403 and "control is off" in refused.json()["error"]
            assert stand_in.stops == []
            assert (await http(base + "nothing")).status == 404
            assert (await http(base + "status.json", "PUT")).status == 405
            foreign = await http(base + "status.json", headers={"Host": f"evil.test:{view.port}"})
            assert foreign.status == 403  # DNS rebinding: another name for this address
        finally:
            await view.close()
        with pytest.raises(OSError):
            await http(base)  # closed with the flight

    run(main(), 20.0)


def test_routes_with_control_refuse_other_pages_and_stop_the_flight() -> None:
    async def main() -> None:
        view, stand_in = await _served(control=True)
        base = view.url
        try:
            assert (await http(base + "hold", "POST")).status == 403  # no header: a form
            other = CONTROL | {"Origin": "http://evil.test"}
            assert (await http(base + "land", "POST", other)).status == 403
            assert stand_in.stops == []
            held = await http(base + "hold", "POST", CONTROL | {"Origin": base.rstrip("/")})
            assert held.status == 202 and held.json()["action"] == "hold"
            landed = await http(base + "land", "POST", CONTROL)
            assert landed.status == 202 and "lands" in landed.json()["detail"]
            assert [land for _, land in stand_in.stops] == [False, True]
            assert all(reason.startswith("browser: ") for reason, _ in stand_in.stops)
        finally:
            await view.close()

    run(main(), 20.0)


def test_the_event_stream_says_hello_then_status_and_lines() -> None:
    async def main() -> None:
        view, _ = await _served(control=False)
        say = view.tee(lambda line: None)
        say("fly: before the page")
        try:
            reading = asyncio.create_task(sse(view.url + "events", 4))
            while view.clients == 0:
                await asyncio.sleep(0.01)
            say("fly: while the page watches")
            events = await reading
        finally:
            await view.close()
        names = [name for name, _ in events]
        assert names[0] == "hello" and "status" in names and "line" in names
        hello = events[0][1]
        assert hello["control"] is False
        assert [e["text"] for e in hello["events"]] == ["before the page"]
        line = next(data for name, data in events if name == "line")
        assert line["text"] == "while the page watches"
        status = next(data for name, data in events if name == "status")
        assert {d["id"] for d in status["drones"]} == {"d1", "d2"}

    run(main(), 20.0)


def test_an_address_in_use_is_exit_3_before_anything_connects() -> None:
    async def main() -> None:
        taken = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
        port = taken.sockets[0].getsockname()[1]
        try:
            mission = parse_mission(example_data(free_port_block(1), 1))
            result = await fly_mission(mission, config(http=f"127.0.0.1:{port}"), say=print)
        finally:
            taken.close()
        assert result.outcome is Outcome.NOT_READY and f"127.0.0.1:{port}" in result.reason

    run(main(), 20.0)


# ------------------------------------------------------------------------------- flights


async def _view_of(lines: list[str], flight: asyncio.Task[Any]) -> str:
    """The view's URL, as the service said it."""
    while True:
        for line in lines:
            if "live view: " in line:
                return line.split("live view: ")[1].split()[0]
        assert not flight.done(), flight.result()
        await asyncio.sleep(0.01)


async def _until_following(base: str, flight: asyncio.Task[Any], t: float = 1.0) -> None:
    """Until the view's status shows the plan (the transition first) ``t`` sim s under way."""
    while True:
        await asyncio.sleep(0.05)
        assert not flight.done(), flight.result()
        st = (await http(base + "status.json")).json()
        if st["mission_time"] is not None and st["mission_time"] >= t:
            return


def _near_truth(position: list[float], rows: list[Any]) -> float:
    """The distance from ``position`` to the nearest of ``rows`` (the mock's true states)."""
    return min(math.dist(position, (r.north, r.east, r.down)) for r in rows)


def test_status_and_events_follow_the_flight_and_control_is_off() -> None:
    """Status during a mock flight: every drone with a stage and a position near the mock's
    ground truth; the stream; hold and land refused (403) without --http-control."""

    async def main() -> None:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST) as fleet:
            rec = fleet.record(rate=50)
            lines: list[str] = []
            flight = asyncio.create_task(
                fly_mission(mission, config(http="127.0.0.1:0"), say=lines.append)
            )
            base = await _view_of(lines, flight)
            await _until_following(base, flight)
            t0 = fleet.now()
            status = (await http(base + "status.json")).json()
            t1 = fleet.now()
            events = await sse(base + "events", 4)
            plan = (await http(base + "plan.json")).json()
            scene = (await http(base + "scene.json")).json()
            refused = [(await http(base + a, "POST", CONTROL)).status for a in ("hold", "land")]
            result = await flight
            rec.close()
        assert refused == [403, 403]
        assert result.outcome is Outcome.OK, result.reason  # refused: the flight went on, arrived
        assert not any("browser" in line for line in lines)
        assert [d["id"] for d in status["drones"]] == [d.id for d in mission.drones]
        for i, d in enumerate(status["drones"]):
            assert d["stage"] in STAGES and d["stage"] == "following", d
            window = [r for r in rec.rows if r.sysid == i + 1 and t0 - 1.0 <= r.t <= t1]
            assert _near_truth(d["position"], window) < 0.5, (d, t0, t1)
        assert status["safety_distance"] == float(mission.limits.safety_distance)
        names = [name for name, _ in events]
        assert names[0] == "hello" and names.count("status") >= 2
        hello = events[0][1]
        assert any("mission clock started" in e["text"] for e in hello["events"])
        assert hello["history"] and all(h["t"] >= 0 for h in hello["history"])
        reread = Plan.from_dict(plan)
        assert [tr.id for tr in reread.trajectories] == [d.id for d in mission.drones]
        assert all(len(d["path"]) == PATH_SAMPLES for d in scene["drones"])

    run(main(), 60.0)


async def _stop_from_the_page(action: str) -> tuple[Any, list[str], MockFleet, list[Any]]:
    """Fly three drones with control on, press ``action`` 1 s into the plan; the result,
    the lines, the fleet (still up) and the ground truth of WATCH sim s after the flight."""
    n = 3
    port = free_port_block(n)
    mission = parse_mission(example_data(port, n))
    fleet = MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST)
    await fleet.__aenter__()
    rec = fleet.record(rate=50)
    lines: list[str] = []
    cfg = config(http="127.0.0.1:0", http_control=True)
    flight = asyncio.create_task(fly_mission(mission, cfg, say=lines.append))
    base = await _view_of(lines, flight)
    await _until_following(base, flight)
    reply = await http(base + action, "POST", CONTROL)
    assert reply.status == 202, reply.body
    result = await flight
    t_end = fleet.now()
    await asyncio.sleep(WATCH / SPEED)
    rec.close()
    return result, lines, fleet, [r for r in rec.rows if r.t >= t_end]


def test_hold_all_from_the_page_holds_the_fleet() -> None:
    async def main() -> None:
        result, lines, fleet, after = await _stop_from_the_page("hold")
        try:
            assert result.outcome is Outcome.INTERRUPTED, result.reason
            assert "browser: the operator holds the fleet" in result.reason
            assert all(s.stage == "holding" for s in result.drones.values()), lines
            assert any("ABORT: browser" in line for line in lines)
            for v in fleet.vehicles:
                assert v.armed and v.mode == "AUTO.LOITER"
            for sysid in (1, 2, 3):  # the ground truth: stopped in the air, and staying
                p = np.array([(r.north, r.east, r.down) for r in after if r.sysid == sysid])
                assert len(p) > 10
                assert float(np.max(np.linalg.norm(p - p[0], axis=1))) < 0.3
                assert p[0, 2] < -1.0
        finally:
            await fleet.__aexit__(None, None, None)

    run(main(), 60.0)


def test_land_all_from_the_page_lands_the_fleet() -> None:
    async def main() -> None:
        result, lines, fleet, _ = await _stop_from_the_page("land")
        try:
            assert result.outcome is Outcome.INTERRUPTED, result.reason
            assert all(s.stage == "done" for s in result.drones.values()), lines
            for v, tr in zip(fleet.vehicles, fleet.truth(), strict=True):
                assert not v.armed
                assert tr.down > -0.2  # on the ground
        finally:
            await fleet.__aexit__(None, None, None)

    run(main(), 90.0)


# ------------------------------------------------------------------------------- browser


async def _chromium(browser: str, tmp: Path, *args: str) -> bytes:
    """Run headless chromium with ``args``; its stdout."""
    proc = await asyncio.create_subprocess_exec(
        browser, "--headless=new", "--disable-gpu", "--no-sandbox", "--no-first-run",
        f"--user-data-dir={tmp / 'chromium-profile'}", "--window-size=1200,800", *args,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    out, _ = await asyncio.wait_for(proc.communicate(), 60.0)
    assert proc.returncode == 0, out[-2000:]
    return out


def test_a_headless_browser_renders_the_flight(tmp_path: Path) -> None:
    """Debian's chromium renders the page of a mock flight (a screenshot kept in the test's
    tmp dir), and, streaming, shows the flight's end."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium on this machine: apt-get install chromium to run this test")
    shot = tmp_path / "live-view.png"

    async def main() -> tuple[Any, bytes, bytes]:
        n = 3
        port = free_port_block(n)
        mission = parse_mission(example_data(port, n))
        view = LiveView("127.0.0.1", 0)
        async with MockFleet(n, speed_factor=SPEED, base_port=port, origin=ORIGIN, **FAST):
            service = FlightService(mission, config(), view.tee(lambda line: None))
            async with serving(view, service):
                result = await service.run()  # whatever its outcome, the page shows it
                budget = "--virtual-time-budget=4000"
                url = view.url + "?stream=0"  # a stream would hold the virtual clock still
                await _chromium(browser, tmp_path, budget, f"--screenshot={shot}", url)
                dom = await _chromium(browser, tmp_path, budget, "--dump-dom", url)
                streaming = asyncio.create_task(
                    _chromium(browser, tmp_path, budget, "--dump-dom", view.url)
                )
                while view.clients == 0:  # the page is streaming: end the flight's view
                    assert not streaming.done(), streaming.result()
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.5)
        return result, dom, await streaming

    result, dom, streamed = run(main(), 120.0)
    print(f"\nlive view screenshot: {shot}")
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    html = dom.decode()
    for d in ("d1", "d2", "d3"):
        assert f'class="drone" data-drone="{d}"' in html  # the top view's markers
        assert f'<tr data-drone="{d}">' in html  # the table's rows
        assert f'data-plan="{d}"' in html
    assert "control is off" in html
    for s in result.drones.values():  # each drone's last stage, in its row
        assert f"{s.stage}</span>" in html.split(f'<tr data-drone="{s.id}">')[1].split("</tr>")[0]
    assert "the flight service stopped" in streamed.decode()  # hello, status, end: streamed
    assert 'data-drone="d1"' in streamed.decode()
