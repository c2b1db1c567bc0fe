"""``on_link_loss: replan`` end to end against sitl_mock (PX4 and ArduCopter, loopback): three
drones fly north in parallel lanes 4.5 m apart, the middle one 6 m ahead of the others; its
link is cut early in the mission. It is released to its own failsafe, and the others, whose
lanes pass beside where it stops, are replanned around its failsafe region and fly on to
their goals. With the link back (``on_link_return: resume``) it is taken back and replanned
to its goal too. On ArduCopter (GUID_TIMEOUT 3 s: a larger region) the lanes are wider and
the flight slower. Everything asserted about the flights comes from the mock's ground truth,
besides the log's records of the replans."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from flights import FAST, ORIGIN, config, example_data, run

from gcs_bezier.mission import parse_mission
from gcs_bezier.report import make_report
from gcs_bezier.service import FlightService, Outcome
from sitl_mock import MockFleet, free_port_block, min_separation

#: replans' switch leads are wall time times the speed factor (tests/test_fly_replan.py)
SPEED = 2.0
LANE = 4.5  # m between lanes: R + 2e = 4 m at e = 1 m, so the first plan is certified
AHEAD = 6.0  # m the middle drone starts ahead of the others
LENGTH = 14.0  # m every drone flies north
CUT_AT = 3.0  # s of the mission's plan (of 14) when the middle drone's link is cut
LOST = 2  # the middle drone's system id (d2)


def _lanes_mission(
    port: int,
    duration: float,
    lane: float = LANE,
    ahead: float = AHEAD,
    tcp: bool = False,
    **policy: str,
) -> tuple[Any, list[Any]]:
    """The three lanes ``lane`` m apart, the middle one ``ahead`` m ahead (``duration`` s:
    room to detour), the mock spawning each drone under its start (a vertical climb);
    ``tcp``: ArduPilot SITL's TCP links (on ``port + 10 i``), else UDP (``port + i``)."""
    data = example_data(port, 3)
    data["name"] = "lanes"
    data["planner"] = {**data["planner"], "duration": duration}
    spawn = []
    for i, (d, east) in enumerate(zip(data["drones"], (-lane, 0.0, lane), strict=True)):
        north = -7.0 + (ahead if east == 0.0 else 0.0)
        d["start"] = {"position": [north, east, -5.0]}
        d["goal"] = {"position": [north + LENGTH, east, -5.0]}
        if tcp:
            d["link"] = f"tcp://127.0.0.1:{port + 10 * i}"
        spawn.append((north, east))
    return parse_mission({**data, "on_link_loss": "replan", **policy}), spawn


@dataclass
class Flown:
    """One flight with d2's link cut at ``t_cut`` (sim s) for ``outage`` sim s."""

    result: Any
    lines: list[str]
    log: list[dict[str, Any]]
    rows: list[Any]
    t_cut: float
    switched: float  # sim s the mission clock passed the first replan's switch instant
    end: list[tuple[bool, str]]  # each vehicle's (armed, mode) at the end of the flight

    def replans(self, cause: str) -> list[dict[str, Any]]:
        return [x for x in self.log if x.get("kind") == "replan" and x.get("cause") == cause]


async def _fly(
    tmp_path: Path,
    mission: Any,
    spawn: list[Any],
    outage: float,
    params: dict,
    cut_at: float,
    flavor: str = "px4",
) -> Flown:
    """Fly ``mission`` on ``flavor`` vehicles with the parameters ``params``, cutting d2's
    link at ``cut_at`` s of the mission's plan for ``outage`` sim s."""
    lines: list[str] = []
    fast: dict[str, Any] = {**FAST, "spawn": spawn}
    if flavor == "ardupilot":
        fast.update(flavor="ardupilot", transport="tcp")
    async with MockFleet(3, speed_factor=SPEED, base_port=port_of(mission), origin=ORIGIN,
                         **fast) as fleet:  # fmt: skip
        for v in fleet.vehicles:
            v.params.update(params)
        rec = fleet.record(rate=50)
        service = FlightService(mission, config(SPEED, log_dir=tmp_path), say=lines.append)
        flight = asyncio.create_task(service.run())
        while service.stream is None or (service.stream.mission_time() or 0.0) < (
            service.mission_start + cut_at
        ):
            assert not flight.done(), flight.result()
            await asyncio.sleep(0.005)
        t_cut = fleet.now()
        fleet.faults(LOST - 1).outage(t_cut, t_cut + outage)
        switched: list[float] = []
        watch = _switch_watch(service, fleet, switched)
        result = await flight
        watch.cancel()
        rec.close()
        end = [(v.armed, v.mode) for v in fleet.vehicles]
    log = [json.loads(x) for x in (tmp_path / "flight.jsonl").read_text().splitlines()]
    assert switched, ("the mission clock never reached a replan's switch", lines[-8:])
    return Flown(result, lines, log, rec.rows, t_cut, switched[0], end)


def port_of(mission: Any) -> int:
    return int(mission.drones[0].link.rsplit(":", 1)[1])


def _switch_watch(service: FlightService, fleet: MockFleet, out: list[float]) -> asyncio.Task:
    """A task that puts into ``out`` the mock's sim time at which the mission clock first
    passes the first replan's switch instant."""

    async def watch() -> None:
        while True:
            s, r = service.stream, service.replanner
            t = s.mission_time() if s is not None else None
            if r.switches and t is not None and t - service.mission_start >= r.switches[0]:
                out.append(fleet.now())
                return
            await asyncio.sleep(0.005)

    return asyncio.create_task(watch())


def test_a_drone_lost_mid_flight_the_others_replanned_around_it_arrive(tmp_path: Path) -> None:
    """d2 silent to the end; PX4's default loss action without RC (Position mode: a
    descent): its region is a vertical cylinder. The others arrive, R from it throughout."""

    async def main() -> None:
        mission, spawn = _lanes_mission(free_port_block(3), 14.0)
        f = await _fly(tmp_path, mission, spawn, 60.0 * SPEED, {}, CUT_AT)
        assert f.result.outcome is Outcome.NOT_ARRIVED, (f.result.reason, f.lines[-8:])
        assert "d2: link lost in flight" in f.result.reason
        assert f.result.drones["d2"].stage == "link lost"
        # not one setpoint to it after its release (a third of the flight in), the others on
        sent = {d: s.setpoints for d, s in f.result.drones.items()}
        assert sent["d2"] < 0.7 * min(sent["d1"], sent["d3"]), sent
        assert any("d2: link lost: released to its own failsafe" in x for x in f.lines), f.lines
        lost = f.replans("lost")
        assert lost and lost[0]["ok"], [x for x in f.log if x.get("kind") == "replan"]
        region = next(x for x in f.log if x.get("kind") == "lost_region")
        assert region["shape"] == "cylinder"
        _assert_at_goals(mission, f.rows, (1, 3))
        _assert_separated(f.rows, mission, f.t_cut, math.inf, f.switched, region)
        # the report names the loss and draws the region
        rep, summary = make_report(tmp_path)
        assert [g.drone for g in rep.lost] == ["d2"] and rep.lost[0].radius == region["radius"]
        assert any(line.startswith("d2 lost") and "cylinder" in line for line in summary)
        assert (tmp_path / "report.png").stat().st_size > 10_000

    run(main(), timeout=90.0)


def test_a_lost_drone_heard_again_is_replanned_back_in_and_arrives(tmp_path: Path) -> None:
    """d2 silent for 2.5 sim s, its loss action Hold (COM_OBL_RC_ACT 5: a sphere), with
    ``on_link_return: resume``: when it is heard again at rest it is taken back (OFFBOARD)
    and replanned to its goal; all three arrive, R apart throughout."""

    async def main() -> None:
        mission, spawn = _lanes_mission(free_port_block(3), 18.0, on_link_return="resume")
        outage = 2.5
        # cut later than the first test: slower lanes, the same speed at the cut
        f = await _fly(tmp_path, mission, spawn, outage, {"COM_OBL_RC_ACT": 5}, 5.5)
        assert f.result.outcome is Outcome.OK, (f.result.reason, f.lines[-8:])
        assert any("d2: heard again" in x and "taking it back" in x for x in f.lines), f.lines
        lost, back = f.replans("lost"), f.replans("back")
        assert lost and lost[0]["ok"] and back and back[0]["ok"], "\n".join(f.lines[-14:])
        region = next(x for x in f.log if x.get("kind") == "lost_region")
        assert region["shape"] == "sphere"
        _assert_at_goals(mission, f.rows, (1, 2, 3))
        assert all(s.stage == "done" for s in f.result.drones.values()), f.result.drones
        _assert_separated(f.rows, mission, f.t_cut, f.t_cut + outage, f.switched, region)

    run(main(), timeout=90.0)


def test_an_ardupilot_drone_lost_mid_flight_the_others_replanned_around_it_arrive(
    tmp_path: Path,
) -> None:
    """ArduCopter (its SITL's TCP links), d2 silent to the end. Its GUIDED setpoints time out
    after GUID_TIMEOUT (default 3 s, read in preflight): the target is advanced by its
    velocity and acceleration for that long, then it stops about it and hovers in GUIDED; a
    GCS failsafe may land it, so its region is a vertical cylinder. Three times PX4's
    timeout makes a larger region: the lanes are 6 m apart (of 4.5) and the flight slower (18
    s of 14), d2 5 m ahead (of 6), so that its region, about 3.7 m in radius (+ R + e: 6.7 m
    from its centre) reaches over the others' lanes, which detour outward about it, but not
    over their goals or where they are at the switch (both ~8.7 m from it). The others arrive, R
    from each other and from d2's true path from the switch on; d2, never commanded again,
    still hovers armed in GUIDED where its timeout stopped it."""
    lane = 6.0

    async def main() -> None:
        mission, spawn = _lanes_mission(
            free_port_block(3, step=10), 18.0, lane=lane, ahead=5.0, tcp=True
        )
        f = await _fly(tmp_path, mission, spawn, 60.0 * SPEED, {}, CUT_AT, "ardupilot")
        assert f.result.outcome is Outcome.NOT_ARRIVED, (f.result.reason, f.lines[-8:])
        assert "d2: link lost in flight" in f.result.reason
        assert f.result.drones["d2"].stage == "link lost"
        sent = {d: s.setpoints for d, s in f.result.drones.items()}
        assert sent["d2"] < 0.7 * min(sent["d1"], sent["d3"]), sent
        released = [x for x in f.lines if "d2: link lost: released to its own failsafe" in x]
        assert released and "GUID_TIMEOUT 3" in released[0], f.lines
        lost = f.replans("lost")
        assert lost and lost[0]["ok"], [x for x in f.log if x.get("kind") == "replan"]
        assert "plan" in lost[0], lost[0]  # a new plan for the others, not the one flown kept
        region = next(x for x in f.log if x.get("kind") == "lost_region")
        assert region["shape"] == "cylinder"
        _assert_at_goals(mission, f.rows, (1, 3))
        _assert_separated(f.rows, mission, f.t_cut, math.inf, f.switched, region)
        r = float(mission.limits.safety_distance)
        assert min_separation(f.rows, 3) >= r
        # the detour, flown: each of the others strays outward of its lane, about the region
        for k in (1, 3):
            east = max(abs(x.east) for x in f.rows if x.sysid == k and x.t >= f.switched)
            assert east > lane + 0.3, (k, east, region)
        # d2 under its own failsafe to the end: armed, in GUIDED, not landed
        assert f.end[LOST - 1] == (True, "GUIDED"), f.end
        last = [x for x in f.rows if x.sysid == LOST][-1]
        assert last.down < -4.0, last

    run(main(), timeout=90.0)


def test_an_ardupilot_drone_heard_again_is_replanned_back_in_and_arrives(
    tmp_path: Path,
) -> None:
    """ArduCopter, d2 silent for 4.5 sim s with ``on_link_return: resume``: past GUID_TIMEOUT
    (3 s) its GUIDED target stops and it hovers where it stopped; the others are replanned
    around its region, as in the test above (the same lanes and flight); heard again at
    rest, it is taken back (GUIDED setpoints again) and replanned from there to its goal. All
    three arrive, R apart throughout (ground truth)."""
    lane = 6.0

    async def main() -> None:
        mission, spawn = _lanes_mission(
            free_port_block(3, step=10), 18.0, lane=lane, ahead=5.0, tcp=True,
            on_link_return="resume",
        )  # fmt: skip
        outage = 4.5
        f = await _fly(tmp_path, mission, spawn, outage, {}, CUT_AT, "ardupilot")
        assert f.result.outcome is Outcome.OK, (f.result.reason, f.lines[-8:])
        assert any("d2: heard again" in x and "taking it back" in x for x in f.lines), f.lines
        lost, back = f.replans("lost"), f.replans("back")
        assert lost and lost[0]["ok"] and back and back[0]["ok"], "\n".join(f.lines[-14:])
        _assert_at_goals(mission, f.rows, (1, 2, 3))
        assert all(s.stage == "done" for s in f.result.drones.values()), f.result.drones
        region = next(x for x in f.log if x.get("kind") == "lost_region")
        _assert_separated(f.rows, mission, f.t_cut, f.t_cut + outage, f.switched, region)
        assert min_separation(f.rows, 3) >= float(mission.limits.safety_distance)

    run(main(), timeout=120.0)


def _assert_at_goals(mission: Any, rows: list[Any], sysids: tuple[int, ...]) -> None:
    """Ground truth, the last sample: each of ``sysids`` within 0.5 m of its goal."""
    final = {row.sysid: row for row in rows}
    for k in sysids:
        goal = mission.drones[k - 1].goal.position
        err = math.dist((final[k].north, final[k].east, final[k].down), goal)
        assert err < 0.5, (mission.drones[k - 1].id, err)


def _assert_separated(
    rows: list[Any],
    mission: Any,
    t_cut: float,
    t_back: float,
    t_switch: float,
    region: dict[str, Any],
) -> None:
    """Ground truth: the three R apart at every instant of the flight; from the switch on,
    the others R from every point the lost drone flew while it was lost (``t_cut`` to
    ``t_back``); and that path inside its failsafe region (what the replan relied on)."""
    r = float(mission.limits.safety_distance)
    by_t: dict[float, dict[int, np.ndarray]] = {}
    for row in rows:
        by_t.setdefault(row.t, {})[row.sysid] = np.array((row.north, row.east, row.down))
    snaps = [s for s in by_t.values() if len(s) == 3]
    assert snaps
    pairs = [
        float(np.linalg.norm(s[a] - s[b])) for s in snaps for a, b in itertools.combinations(s, 2)
    ]
    assert min(pairs) >= r, min(pairs)
    lost = np.array([s[LOST] for t, s in by_t.items() if t_cut <= t < t_back and LOST in s])
    others = [s[k] for t, s in by_t.items() if t_switch <= t < t_back for k in (1, 3) if k in s]
    assert len(lost) and others
    gap = min(float(np.min(np.linalg.norm(lost - q, axis=1))) for q in others)
    assert gap >= r, gap
    d = lost - np.array(region["center"], float)
    if region["shape"] == "cylinder":
        d = d[:, :2]
    assert float(np.max(np.linalg.norm(d, axis=1))) <= region["radius"], region
