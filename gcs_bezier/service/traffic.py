"""Traffic as moving obstacles: what :class:`~gcs_bezier.link.traffic.TrafficListener` hears
on the drones' links (ADSB_VEHICLE, MAVLink vehicles not of the mission) becomes a sphere in
the fleet frame, moving at its reported velocity, handed to the replanner
(:meth:`~.replanning.Replanner.add`) as the live feed's obstacles are.

* id ``adsb:ICAO`` (6 hex digits) or ``mav:SYSID``; radius ``traffic_radius`` (ADS-B, manned
  aircraft: 10 m by default) or ``traffic_drone_radius`` (a MAVLink vehicle, a small drone:
  2 m); an ADS-B report without a valid altitude is a vertical cylinder of that radius.
* centre moved back to mission time 0 from the instant it was measured (arrival minus the
  report's age), ``appear_at`` the mission time it is handed on.
* the least delayed of the recent reports: a report's measured instant is its arrival minus
  its age, and a report that waited (in a socket, or for a busy ground station) seems measured
  later than it was, so its intruder seems behind where it was: at 2 m/s, 0.3 m for 0.1 s of
  sim time. Of the reports of the last :data:`WINDOW` wall seconds at the latest report's
  velocity (the drones relay the same traffic: several copies a second), the one whose track
  is furthest along that velocity is taken; it is also the one least off the obstacle handed
  on, so that waiting alone hands nothing on again.
* debounced: an intruder is handed on when it is new, or when its position predicted from the
  obstacle handed on last is more than ``drift`` off that report (:func:`drift_threshold`); at
  most once every :data:`HAND_ON_INTERVAL` wall seconds for all intruders together (each hand-on
  costs a check or a replan of the fleet), the recent reports of each kept meanwhile.
* an intruder not heard for :data:`STALE` seconds is said to be stale, once; its obstacle
  stays in the mission, moving on at its last velocity (the replanner takes no removals).
* reports more than :data:`MAX_RANGE` m from the mission origin are ignored, and at most
  :data:`MAX_INTRUDERS` intruders are tracked (each one adds drone x obstacle pairs to a replan).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..frames import FleetFrame
from ..link.traffic import TrafficListener, TrafficReport
from ..mission import MissionError, Obstacle
from .context import FlightContext

__all__ = [
    "HAND_ON_INTERVAL",
    "MAX_INTRUDERS",
    "MAX_RANGE",
    "STALE",
    "TrafficTracker",
    "drift_threshold",
    "open_traffic",
]

HAND_ON_INTERVAL = 0.3  # wall s at least between two hand-ons to the replanner
STALE = 5.0  # sim s without a report: the intruder is said to be stale
MAX_RANGE = 10_000.0  # m from the mission origin: farther traffic is not an obstacle here
MAX_INTRUDERS = 16
TICK = 0.05  # wall s between looks at the reports
MIN_DRIFT = 0.25  # m
DRIFT_FRACTION = 0.1  # of the radius
WINDOW = 0.5  # wall s of reports the least delayed is taken from
SAME_VELOCITY = 0.5  # m/s: reports this close to the latest's velocity are of its track


def drift_threshold(radius: float) -> float:
    """How far the reported position may be off the one predicted from the obstacle handed on
    before it is handed on again: a tenth of its radius, at least 0.25 m (1 m for ADS-B at
    10 m, 0.25 m for a drone at 2 m): the margin the radius keeps is eaten by no more."""
    return max(MIN_DRIFT, DRIFT_FRACTION * radius)


@dataclass
class _Intruder:
    key: str
    latest: TrafficReport
    recent: deque[TrafficReport] = field(default_factory=lambda: deque(maxlen=64))
    pending: bool = True  # a report not looked at yet
    handed: Obstacle | None = None
    stale: bool = False
    hand_ons: int = 0


class TrafficTracker:
    """Reports in (:meth:`report`, from the event loop), obstacles out (``add``), every
    :data:`TICK` wall seconds while :meth:`start`'s task runs. ``mission_time()`` is None until
    the mission clock starts: reports wait until then."""

    def __init__(
        self,
        frame: FleetFrame,
        mission_time: Callable[[], float | None],
        add: Callable[[list[Obstacle]], None],
        say: Callable[[str], None],
        *,
        adsb_radius: float = 10.0,
        drone_radius: float = 2.0,
        speed_factor: float = 1.0,
        interval: float = HAND_ON_INTERVAL,
        stale: float = STALE,
    ) -> None:
        for name, r in (("traffic_radius", adsb_radius), ("traffic_drone_radius", drone_radius)):
            if not (r > 0 and math.isfinite(r)):
                raise ValueError(f"{name} must be > 0 m, got {r}")
        self.frame = frame
        self.mission_time = mission_time
        self.add = add
        self.say = say
        self.adsb_radius = float(adsb_radius)
        self.drone_radius = float(drone_radius)
        self.speed_factor = float(speed_factor)
        self.interval = float(interval)
        self.stale = float(stale)
        self.intruders: dict[str, _Intruder] = {}
        self.hand_ons = 0  # calls of add
        self.ignored = 0  # reports out of range or past MAX_INTRUDERS
        self._last_hand_on = -math.inf
        self._told_full = False
        self._task: asyncio.Task[None] | None = None
        self.listener: TrafficListener | None = None  # what feeds it, closed with it

    # -- in ----------------------------------------------------------------------------------
    def report(self, r: TrafficReport) -> None:
        """Keep the latest report of its intruder (the newest measurement wins)."""
        it = self.intruders.get(r.key)
        if it is None:
            if len(self.intruders) >= MAX_INTRUDERS:
                self.ignored += 1
                if not self._told_full:
                    self._told_full = True
                    self.say(f"traffic: more than {MAX_INTRUDERS} intruders: {r.key} ignored")
                return
            self.intruders[r.key] = _Intruder(r.key, r)
            self.intruders[r.key].recent.append(r)
            return
        it.recent.append(r)
        if r.received - r.age / self.speed_factor < it.latest.received - it.latest.age / (
            self.speed_factor
        ):
            return  # older than what is known (another drone relayed it later)
        it.latest, it.pending = r, True
        if it.stale:
            it.stale = False
            self.say(f"traffic: {r.key} heard again")

    # -- conversion --------------------------------------------------------------------------
    def radius(self, key: str) -> float:
        return self.adsb_radius if key.startswith("adsb:") else self.drone_radius

    def measured(self, r: TrafficReport, now: float, wall: float) -> tuple[np.ndarray, float]:
        """The fleet-frame position of ``r`` and the mission time it was measured at (mission
        time ``now`` at monotonic wall time ``wall``)."""
        p = self.frame.to_ned(r.lat, r.lon, r.alt if r.alt is not None else self.frame.origin.alt)
        t = now - (wall - r.received) * self.speed_factor - r.age
        return np.asarray(p, dtype=float), t

    def obstacle(self, r: TrafficReport, now: float, wall: float) -> Obstacle:
        """The moving obstacle of ``r``, known from mission time ``now``."""
        p, t = self.measured(r, now, wall)
        v = np.asarray(r.velocity, dtype=float)
        column = r.alt is None
        if column:
            v[2] = 0.0
        return Obstacle.model_validate(
            {
                "id": r.key,
                "type": "cylinder" if column else "sphere",
                "center": [float(x) for x in p - v * t],
                "radius": self.radius(r.key),
                "velocity": [float(x) for x in v],
                "appear_at": max(0.0, float(now)),
            }
        )

    def least_delayed(self, it: _Intruder, now: float, wall: float) -> TrafficReport:
        """Of the reports of the last :data:`WINDOW` wall seconds at the latest's velocity, the
        one whose track (its position moved back to mission time 0) is furthest along that
        velocity: the one that waited least (module docstring); the latest when standing
        still. Their positions are converted in one call: a conversion per report per step
        would cost the event loop milliseconds a second with many drones relaying."""
        v = np.asarray(it.latest.velocity, dtype=float)
        speed = float(np.linalg.norm(v))
        if speed < 1e-6:
            return it.latest
        latest_v = it.latest.velocity
        cands = [
            r
            for r in it.recent
            if wall - r.received <= WINDOW and math.dist(r.velocity, latest_v) <= SAME_VELOCITY
        ]
        if len(cands) < 2:
            return cands[0] if cands else it.latest
        origin_alt = self.frame.origin.alt
        p = self.frame.to_ned(
            np.array([r.lat for r in cands]),
            np.array([r.lon for r in cands]),
            np.array([r.alt if r.alt is not None else origin_alt for r in cands]),
        )
        received = np.array([r.received for r in cands])
        age = np.array([r.age for r in cands])
        t = now - (wall - received) * self.speed_factor - age  # as measured() has it
        return cands[int(np.argmax((p - t[:, None] * v) @ v))]

    def drift(
        self, it: _Intruder, now: float, wall: float, r: TrafficReport | None = None
    ) -> float:
        """How far report ``r`` (default the latest) is from where the obstacle handed on says
        it is then."""
        assert it.handed is not None
        p, t = self.measured(it.latest if r is None else r, now, wall)
        d = p - it.handed.center_at(t)
        if it.handed.type == "cylinder":
            d = d[:2]
        return float(np.linalg.norm(d))

    # -- out ---------------------------------------------------------------------------------
    def step(self, wall: float | None = None) -> list[Obstacle]:
        """Hand on what is due (new, drifted) and say what went stale; the obstacles handed."""
        wall = time.monotonic() if wall is None else wall
        self._check_stale(wall)
        now = self.mission_time()
        if now is None or wall - self._last_hand_on < self.interval:
            return []
        out: list[Obstacle] = []
        for it in self.intruders.values():
            if not it.pending:
                continue
            it.pending = False
            r = self.least_delayed(it, now, wall)
            p, _ = self.measured(r, now, wall)
            if float(np.linalg.norm(p[:2])) > MAX_RANGE:
                self.ignored += 1
                continue
            if it.handed is not None and self.drift(it, now, wall, r) <= drift_threshold(
                it.handed.radius
            ):
                continue
            try:
                ob = self.obstacle(r, now, wall)
            except MissionError as exc:
                self.ignored += 1
                self.say(f"traffic: {r.key}: not an obstacle ({' '.join(str(exc).split())[:120]})")
                continue
            if it.handed is None:
                name = f" ({r.callsign})" if r.callsign else ""
                speed = math.hypot(*r.velocity)
                self.say(
                    f"traffic: {r.key}{name} at {p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f} m, "
                    f"{speed:.1f} m/s: a {ob.type} of {ob.radius:g} m"
                )
            it.handed = ob
            it.hand_ons += 1
            out.append(ob)
        if out:
            self._last_hand_on = wall
            self.hand_ons += 1
            self.add(out)
        return out

    def _check_stale(self, wall: float) -> None:
        for it in self.intruders.values():
            silent = (wall - it.latest.received) * self.speed_factor
            if not it.stale and silent > self.stale:
                it.stale = True
                self.say(
                    f"traffic: {it.key}: no report for {silent:.1f} s (stale); its obstacle "
                    "stays, moving on at its last velocity"
                )

    async def run(self) -> None:
        """:meth:`step` every :data:`TICK` wall seconds (cancel to stop)."""
        while True:
            self.step()
            await asyncio.sleep(TICK)

    def start(self) -> None:
        """Run :meth:`run` as a task."""
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self.run(), name="traffic")

    def close(self) -> None:
        """Stop the task and the listener."""
        if self._task is not None:
            self._task.cancel()
            self._task = None
        if self.listener is not None:
            self.listener.close()


def open_traffic(
    ctx: FlightContext, add: Callable[[list[Obstacle]], None]
) -> TrafficTracker | None:
    """The tracker of one flight, listening on every drone's link, its task started (None when
    ``traffic`` is off). Foreign MAVLink vehicles are taken only when unsigned frames are (no
    signing, or ``allow_unsigned``): a vehicle that is not ours does not sign with our key."""
    cfg = ctx.config
    if not cfg.traffic:
        return None

    def mission_time() -> float | None:
        t = ctx.stream.mission_time() if ctx.stream is not None else None
        return None if t is None or ctx.resumed else t - ctx.mission_start

    tracker = TrafficTracker(
        ctx.fleet_frame,
        mission_time,
        add,
        lambda line: ctx.say(line),
        adsb_radius=cfg.traffic_radius,
        drone_radius=cfg.traffic_drone_radius,
        speed_factor=cfg.speed_factor,
    )
    own = {a.link.system_id for a in ctx.agents if a.link.system_id is not None}
    foreign = cfg.signing_key is None or cfg.allow_unsigned
    tracker.listener = TrafficListener(tracker.report, own, foreign=foreign)
    for a in ctx.agents:
        tracker.listener.attach(a.link.conn)
    tracker.start()
    if not foreign:
        ctx.say("traffic: signed links: only ADSB_VEHICLE from our own drones is taken")
    return tracker
