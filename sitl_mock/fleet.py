"""MockFleet: N mock vehicles in one asyncio loop, one physics task, one link per vehicle.

::

    async with MockFleet(3, speed_factor=10) as fleet:
        print(fleet.urls())            # where a ground station connects
        await fleet.sleep(5.0)         # five sim seconds
        print(fleet.truth())           # true states, fleet frame
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .faults import Faults, load_faults
from .link import TcpLink, UdpLink, VehicleLink
from .shared import SharedTcp, SharedUdp
from .signing import UNSIGNED_ACCEPTED, SigningError, parse_signing_key
from .stall_free_clock import installed
from .traffic import Intruder, TrafficSource
from .truth import TruthRecorder, TruthRow

__all__ = ["MockFleet", "FleetError", "parse_spawn", "DEFAULT_ORIGIN"]

log = logging.getLogger(__name__)

DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)
MODELS = ("ideal", "px4", "ardupilot")  # vehicle models; None: the flavor's own
UDP_BASE_PORT = 14540
TCP_BASE_PORT = 5760
TCP_PORT_STEP = 10
RESYNC_LAG = 0.5  # wall seconds behind schedule after which the schedule restarts from now
STAGGER = 0.1  # sim s over which the vehicles' boot instants are spread
BATCH = 64  # physics steps run back to back at most before yielding to the links


class FleetError(ValueError):
    """A fleet configuration that cannot be used."""


def parse_spawn(
    spawn: str | Path | Sequence[Sequence[float]] | None, n: int
) -> list[tuple[float, float]]:
    """Spawn offsets (north, east) in metres from the fleet origin, one per vehicle.

    ``"grid:S"``: a square grid S metres apart, row-major (row = north, column = east), vehicle 0
    at the origin.  A path: a YAML file with a list of [north, east].  A sequence: used as is.
    """
    if spawn is None:
        spawn = "grid:3"
    if isinstance(spawn, str) and spawn.startswith("grid:"):
        try:
            spacing = float(spawn[5:])
        except ValueError as e:
            raise FleetError(f"bad spawn {spawn!r}: expected grid:SPACING in metres") from e
        if not (spacing > 0 and math.isfinite(spacing)):
            raise FleetError(f"bad spawn {spawn!r}: spacing must be > 0")
        cols = max(1, math.ceil(math.sqrt(n)))
        return [((i // cols) * spacing, (i % cols) * spacing) for i in range(n)]
    if isinstance(spawn, (str, Path)):
        path = Path(spawn)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as e:
            raise FleetError(f"cannot read spawn file {path}: {e.strerror}") from e
        except yaml.YAMLError as e:
            raise FleetError(f"spawn file {path} is not valid YAML: {e}") from e
        if not isinstance(data, list):
            raise FleetError(f"spawn file {path}: expected a list of [north, east]")
        spawn = data
    out: list[tuple[float, float]] = []
    for k, p in enumerate(spawn):
        try:
            ne = tuple(float(x) for x in p)
        except (TypeError, ValueError) as e:
            raise FleetError(f"spawn entry {k}: expected [north, east], got {p!r}") from e
        if len(ne) != 2 or not all(math.isfinite(x) for x in ne):
            raise FleetError(f"spawn entry {k}: expected [north, east], got {p!r}")
        out.append((ne[0], ne[1]))
    if len(out) < n:
        raise FleetError(f"spawn lists {len(out)} positions for {n} vehicles")
    return out[:n]


class _Vehicle:
    """One vehicle of the fleet: its brain, its link and its faults."""

    __slots__ = ("index", "sysid", "ap", "link", "faults", "config", "reboot")

    def __init__(self, index: int, ap: Any, link: VehicleLink, faults: Faults, config: Any):
        self.index = index
        self.sysid = index + 1
        self.ap = ap
        self.link = link
        self.faults = faults
        self.config = config
        self.reboot: Any = None


class MockFleet:
    """N mock MAVLink vehicles: use as ``async with MockFleet(n, ...) as fleet``.

    Vehicle i has system id i + 1, component 1.  UDP (PX4 SITL): it sends to
    ``host:base_port + i`` (base 14540) until a ground station talks, then to the address
    of the first valid MAVLink frame (moved only by a valid frame from another address).
    TCP (ArduPilot SITL): it listens on ``host:base_port + 10 * i`` (base 5760).  With
    ``shared_link`` every vehicle is behind one endpoint instead, as behind one radio or one
    router (:mod:`sitl_mock.shared`): UDP, all send from one socket to ``base_port``; TCP, one
    server on ``base_port`` carries them all.  Times are sim seconds (``wall * speed_factor``).

    ``model`` picks the vehicle model ("ideal", "px4", "ardupilot"; None: the flavor's fitted
    model), ``clock_rate`` the vehicle boot-clock seconds per sim second (a slow SITL: 0.95),
    ``wind`` and ``noise`` the seeded disturbances of :mod:`sitl_mock.model` (off: None).
    ``origin_alt_error``: metres each vehicle's origin altitude is off the true ground's (one
    number for all, or one per vehicle; PX4 SITL showed -1.7 to +0.4 m per boot).

    ``signing_key`` (32 bytes, 64 hex digits or a passphrase, shared by every vehicle) turns on
    MAVLink 2 signing: each vehicle signs all it sends and drops unsigned or badly signed
    messages, counted in ``fleet.stats(i)`` (see :mod:`sitl_mock.signing`).

    ``intruders``: aircraft not of the fleet that every vehicle reports (ADSB_VEHICLE) or
    hears (a foreign MAVLink drone), :class:`sitl_mock.traffic.Intruder` or its fields as a
    dict; more with :meth:`add_intruder`, their true tracks in ``fleet.traffic.intruders``.
    """

    def __init__(
        self,
        n: int = 1,
        *,
        flavor: str = "px4",
        origin: tuple[float, float, float] = DEFAULT_ORIGIN,
        spawn: str | Path | Sequence[Sequence[float]] | None = "grid:3",
        speed_factor: float = 1.0,
        faults: str | Path | Mapping[str, Any] | None = None,
        record: str | Path | None = None,
        record_rate: float | None = None,
        transport: str = "udp",
        host: str = "127.0.0.1",
        base_port: int | None = None,
        local_base_port: int | None = None,
        seed: int = 0,
        physics_rate: float = 250.0,
        estimate_delay: float | None = None,
        spool_up: float | None = None,
        signing_key: bytes | str | None = None,
        model: str | None = None,
        clock_rate: float = 1.0,
        wind: Any = None,
        noise: Any = None,
        origin_alt_error: float | Sequence[float] = 0.0,
        shared_link: bool = False,
        intruders: Sequence[Intruder | Mapping[str, Any]] = (),
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise FleetError(f"need at least one vehicle, got {n!r}")
        if n > 254:
            raise FleetError(f"at most 254 vehicles (system ids 1..254), got {n}")
        if flavor not in ("px4", "ardupilot"):
            raise FleetError(f"flavor must be px4 or ardupilot, got {flavor!r}")
        if transport not in ("udp", "tcp"):
            raise FleetError(f"transport must be udp or tcp, got {transport!r}")
        if not (speed_factor > 0 and math.isfinite(speed_factor)):
            raise FleetError(f"speed factor must be > 0, got {speed_factor}")
        if model is not None and model not in MODELS:
            raise FleetError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
        if not (clock_rate > 0 and math.isfinite(clock_rate)):
            raise FleetError(f"clock rate must be > 0, got {clock_rate}")
        if not (physics_rate > 0 and math.isfinite(physics_rate)):
            raise FleetError(f"physics rate must be > 0 Hz, got {physics_rate}")
        if len(origin) != 3 or not all(math.isfinite(float(x)) for x in origin):
            raise FleetError(f"origin must be (lat, lon, alt), got {origin!r}")
        if not (-90 <= origin[0] <= 90 and -180 <= origin[1] <= 180):
            raise FleetError(f"origin latitude/longitude out of range: {origin!r}")
        self.n = n
        self.flavor = flavor
        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        self.spawn = parse_spawn(spawn, n)
        self.speed_factor = float(speed_factor)
        self.transport = transport
        self.host = host
        step = 1 if transport == "udp" else TCP_PORT_STEP
        if base_port is None:
            base_port = UDP_BASE_PORT if transport == "udp" else TCP_BASE_PORT
        if not (1 <= base_port and base_port + step * (n - 1) <= 65535):
            raise FleetError(f"ports {base_port}..{base_port + step * (n - 1)} out of range")
        if local_base_port is not None and not (
            1 <= local_base_port and local_base_port + n - 1 <= 65535
        ):
            raise FleetError(f"local ports from {local_base_port} out of range")
        if shared_link:
            step = 0  # one port for every vehicle: one radio, one router
        self.base_port = base_port
        self.port_step = step
        self.shared_link = shared_link
        local = local_base_port or 0
        self._shared: SharedUdp | SharedTcp | None = None
        if shared_link:
            self._shared = (
                SharedUdp(host, local) if transport == "udp" else SharedTcp(host, base_port)
            )
        self.local_base_port = local_base_port
        self.seed = int(seed)
        self.physics_rate = float(physics_rate)
        self.dt = 1.0 / self.physics_rate
        self.estimate_delay = estimate_delay
        self.spool_up = spool_up
        self.model = model
        self.clock_rate = float(clock_rate)
        self.wind = wind
        self.noise = noise
        errs = (
            [float(origin_alt_error)] * n
            if isinstance(origin_alt_error, int | float)
            else [float(x) for x in origin_alt_error]
        )
        if len(errs) != n or not all(math.isfinite(x) for x in errs):
            raise FleetError(f"origin_alt_error: one number or {n}, got {origin_alt_error!r}")
        self.origin_alt_error = errs
        try:
            self.signing_key = None if signing_key is None else parse_signing_key(signing_key)
        except SigningError as e:
            raise FleetError(str(e)) from e
        self._faults = load_faults(faults, n, self.seed)
        try:
            self.traffic = TrafficSource(
                self.origin, [i if isinstance(i, Intruder) else Intruder(**i) for i in intruders]
            )
        except (TypeError, ValueError) as e:
            raise FleetError(f"intruder: {e}") from e
        self._record_path = record
        self._record_rate = record_rate
        self._recorders: list[TruthRecorder] = []
        self._vehs: list[_Vehicle] = []
        self._task: asyncio.Task[None] | None = None
        self._sim = 0.0
        self.steps = 0
        self.worst_lag = 0.0
        self.late_steps = 0
        self.excluded_steps = 0  # late steps whose CPU the stall-free clock left out
        self.resyncs = 0
        self.step_errors = 0
        self._wall0 = 0.0
        self._schedule: list[tuple[float, float]] = [(0.0, 0.0)]  # (sim from, wall t0)
        self._cpu0 = 0.0
        self._wall_end: float | None = None
        self._cpu_end: float | None = None
        self.started = False

    # ------------------------------------------------------------------ clock
    def now(self) -> float:
        """Sim seconds since start (the time of the last physics step)."""
        return self._sim

    def wall_time(self, sim: float | Sequence[float]) -> Any:
        """The monotonic wall time at which the physics step of sim time ``sim`` was due (its
        schedule, moved on by every resync), for comparing the truth with the ground's clock."""
        t = np.asarray(sim, dtype=float)
        sims = np.array([s for s, _ in self._schedule])
        t0s = np.array([w for _, w in self._schedule])
        i = np.clip(np.searchsorted(sims, t, side="right") - 1, 0, len(sims) - 1)
        return t0s[i] + t / self.speed_factor

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> MockFleet:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def start(self) -> None:
        """Create the vehicles, open their links and start the physics task."""
        from .autopilot import Autopilot, VehicleConfig

        if self.started:
            raise RuntimeError("fleet already started")
        self.started = True
        if self._record_path is not None:
            try:
                self._recorders.append(TruthRecorder(self._record_path, self._record_rate))
            except OSError as e:
                raise FleetError(f"cannot write {self._record_path}: {e.strerror}") from e
        try:
            for i in range(self.n):
                kw: dict[str, Any] = dict(
                    index=i,
                    flavor=self.flavor,
                    spawn_ned=self.spawn[i],
                    origin=self.origin,
                    seed=self.seed * 1000 + i,
                    refuse_arm=self._faults[i].refuse_arm,
                    boot_time=-self.boot_stagger(i),
                    model=self.model,
                    clock_rate=self.clock_rate,
                    origin_alt_error=self.origin_alt_error[i],
                    wind=self.wind,
                    noise=self.noise,
                )
                if self.estimate_delay is not None:
                    kw["estimate_delay"] = self.estimate_delay
                if self.spool_up is not None:
                    kw["spool_up"] = self.spool_up
                config = VehicleConfig(**kw)
                ap = Autopilot(config)
                link = self._make_link(i, ap)
                v = _Vehicle(i, ap, link, self._faults[i], config)
                self._vehs.append(v)
                await link.start()
            self._wall0 = time.monotonic()
            self._schedule = [(0.0, self._wall0)]
            self._cpu0 = time.process_time()
            self._task = asyncio.create_task(self._physics(), name="sitl_mock physics")
        except BaseException:
            await self.stop()
            raise

    @staticmethod
    def boot_stagger(i: int) -> float:
        """How long before the mock's start vehicle i booted (sim s, under 0.1 s).

        Real multi-vehicle SITL instances boot one after another; spreading the boot instants
        spreads the vehicles' telemetry phases, so the streams of N vehicles do not all fall
        on the same physics step.
        """
        return round((i * 0.6180339887) % 1.0 * STAGGER, 6)

    def _make_link(self, i: int, ap: Any) -> VehicleLink:
        sysid = ap.system_id
        compid = ap.component_id

        faults = self._faults[i]
        signing: dict[str, Any] = dict(
            signing_key=self.signing_key, accepted_unsigned=UNSIGNED_ACCEPTED[self.flavor]
        )

        def handler(msg: Any, ap: Any = ap) -> list[Any]:
            if faults.refuse_arm != ap.config.refuse_arm:
                ap.config.refuse_arm = faults.refuse_arm  # a runtime change applies at once
            return ap.handle(msg, self._sim)

        if self.transport == "udp":
            local = 0 if self.local_base_port is None else self.local_base_port + i
            shared_udp = self._shared if isinstance(self._shared, SharedUdp) else None
            return UdpLink(
                sysid,
                compid,
                handler,
                self,
                self._faults[i],
                host=self.host,
                remote_port=self.base_port + self.port_step * i,
                local_port=local,
                shared=shared_udp,
                **signing,
            )
        return TcpLink(
            sysid,
            compid,
            handler,
            self,
            self._faults[i],
            host=self.host,
            port=self.base_port + self.port_step * i,
            shared=self._shared if isinstance(self._shared, SharedTcp) else None,
            **signing,
        )

    async def stop(self) -> None:
        """Stop physics, close links, flush and close recordings.  Idempotent."""
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None
            self._wall_end = time.monotonic()
            self._cpu_end = time.process_time()
        for v in self._vehs:
            await v.link.close()
        for r in self._recorders:
            r.close()

    # ------------------------------------------------------------------ physics
    async def _physics(self) -> None:
        dt = self.dt
        wall_dt = dt / self.speed_factor
        t0 = self._wall0
        k = 0
        batch = 0
        mono = time.monotonic
        while True:
            deadline = t0 + (k + 1) * wall_dt
            now = mono()
            if now < deadline:
                await asyncio.sleep(deadline - now)
                batch = 0
                now = mono()
            lag = now - deadline
            if lag > self.worst_lag:
                self.worst_lag = lag
            if lag > wall_dt:
                self.late_steps += 1
            if lag > RESYNC_LAG:
                # Too far behind to catch up sensibly: restart the schedule from now.
                t0 += lag
                self.resyncs += 1
                self._schedule.append((k * dt, t0))
            k += 1
            clock = installed() if lag > wall_dt else None
            if clock is None:
                self._step(dt, k * dt)
            else:
                # behind schedule on a clock shared with the ground station: the vehicles'
                # own computers would have done this step, not the ground's (docs/sitl-mock.md)
                cpu = time.thread_time()
                self._step(dt, k * dt)
                clock.exclude(time.thread_time() - cpu)
                self.excluded_steps += 1
            batch += 1
            if batch >= BATCH:
                batch = 0
                await asyncio.sleep(0)

    def _step(self, dt: float, sim: float) -> None:
        self._sim = sim
        self.steps += 1
        # Every vehicle's messages of this step go out together after the physics: back to
        # back, the datagrams cost the ground station fewer wake-ups (the same datagrams, in
        # the same order per link, with the same sim time).
        outbox: list[tuple[VehicleLink, list[Any]]] = []
        for v in self._vehs:
            f = v.faults
            if f.reboots and not self._reboot_check(v, sim):
                continue
            ap = v.ap
            if f.refuse_arm != v.config.refuse_arm:
                v.config.refuse_arm = f.refuse_arm
            try:
                out = ap.step(dt, sim)
                tel = ap.telemetry(sim)
            except Exception:
                self.step_errors += 1
                if self.step_errors == 1:
                    log.exception("sysid %d: vehicle step failed", v.sysid)
                continue
            if out:
                outbox.append((v.link, out))
            if tel:
                outbox.append((v.link, tel))
        for link, msgs in outbox:
            link.send(msgs)
        if self.traffic.intruders:
            self.traffic.step(sim, self._vehs)
        for r in self._recorders:
            if r.due(sim):
                r.sample(sim, [(v.sysid, v.ap.truth()) for v in self._vehs])

    def _reboot_check(self, v: _Vehicle, sim: float) -> bool:
        """Handle a vehicle's reboot windows; False while it is down (no physics, silent)."""
        r = v.reboot
        if r is None:
            r = v.faults.rebooting(sim)
            if r is None:
                return True
            v.reboot = r
            v.link.rebooting = True
            log.info("sysid %d: rebooting at t=%.2f for %.2f s", v.sysid, sim, r.down)
        if sim < r.end:
            return False
        r.done = True
        v.reboot = None
        v.ap.reboot(sim)
        v.link.reset_encoder()
        v.link.rebooting = False
        return True

    # ------------------------------------------------------------------ API
    @property
    def vehicles(self) -> list[Any]:
        """The vehicles' Autopilot objects, index i = system id i + 1."""
        return [v.ap for v in self._vehs]

    @property
    def links(self) -> list[VehicleLink]:
        """The vehicles' links."""
        return [v.link for v in self._vehs]

    def faults(self, i: int) -> Faults:
        """Vehicle i's faults; change them at runtime (times are sim seconds)."""
        return self._faults[i]

    def reboot(self, i: int, down: float = 2.0) -> None:
        """Reboot vehicle i now: silent for ``down`` sim seconds, then back disarmed."""
        self._faults[i].reboot(self._sim, down)

    def truth(self) -> list[TruthRow]:
        """Every vehicle's true state now, fleet frame (NED about the origin), index = i."""
        t = self._sim
        return [TruthRow(t, v.sysid, *v.ap.truth()) for v in self._vehs]

    def record(self, path: str | Path | None = None, rate: float | None = None) -> TruthRecorder:
        """Start recording truth (in memory, and to ``path`` if given) at ``rate`` Hz or every
        physics step; stop with ``recorder.close()``."""
        r = TruthRecorder(path, rate, keep=True)
        self._recorders.append(r)
        return r

    def add_intruder(self, intruder: Intruder | Mapping[str, Any]) -> Intruder:
        """One more intruder, also while the fleet runs; given as fields, it is at ``start``
        and reported from now unless ``t0`` / ``appear`` say otherwise."""
        if not isinstance(intruder, Intruder):
            try:
                intruder = Intruder(**{"t0": self._sim, "appear": self._sim, **intruder})
            except (TypeError, ValueError) as e:
                raise FleetError(f"intruder: {e}") from e
        self.traffic.add(intruder)
        return intruder

    def port(self, i: int) -> int:
        """The UDP port vehicle i sends to, or the TCP port it listens on."""
        return self.base_port + self.port_step * i

    def url(self, i: int, client: str = "mavsdk") -> str:
        """Connection URL for vehicle i: ``client`` is "mavsdk" or "pymavlink"."""
        port = self.port(i)
        if self.transport == "udp":
            return f"udpin://0.0.0.0:{port}" if client == "mavsdk" else f"udpin:{self.host}:{port}"
        return f"tcpout://{self.host}:{port}" if client == "mavsdk" else f"tcp:{self.host}:{port}"

    def urls(self, client: str = "mavsdk") -> list[str]:
        """Connection URLs of all vehicles."""
        return [self.url(i, client) for i in range(self.n)]

    async def sleep(self, sim_seconds: float) -> None:
        """Sleep for a duration in sim seconds."""
        await asyncio.sleep(sim_seconds / self.speed_factor)

    async def wait_for(
        self, predicate: Callable[[], Any], timeout: float, poll: float = 0.01
    ) -> Any:
        """Wait until ``predicate()`` is truthy (checked every ``poll`` sim s); TimeoutError
        after ``timeout`` sim seconds."""
        end = self._sim + timeout
        wall_end = time.monotonic() + timeout / self.speed_factor + 5.0
        while True:
            value = predicate()
            if value:
                return value
            if self._sim >= end or time.monotonic() > wall_end:
                raise TimeoutError(f"condition not met within {timeout} sim s")
            await asyncio.sleep(max(poll / self.speed_factor, 0.001))

    def stats(self, i: int) -> dict[str, int]:
        """Link counters of vehicle i merged with the vehicle's own counters."""
        v = self._vehs[i]
        out: dict[str, int] = dict(v.link.stats)
        for k, val in dict(getattr(v.ap, "stats", {}) or {}).items():
            out[k if k not in out else f"ap_{k}"] = val
        return out

    def timing(self) -> dict[str, float]:
        """Physics timing: steps, sim time, wall time, worst lag (wall s), CPU fraction."""
        wall_end = self._wall_end if self._wall_end is not None else time.monotonic()
        cpu_end = self._cpu_end if self._cpu_end is not None else time.process_time()
        wall = max(wall_end - self._wall0, 1e-9)
        return {
            "steps": self.steps,
            "sim_time": self._sim,
            "wall_time": wall,
            "worst_lag": self.worst_lag,
            "late_steps": self.late_steps,
            "excluded_steps": self.excluded_steps,
            "resyncs": self.resyncs,
            "step_errors": self.step_errors,
            "cpu": (cpu_end - self._cpu0) / wall,
        }

    def stats_lines(self) -> list[str]:
        """One line per vehicle with its nonzero counters, then one line of physics timing."""
        lines = []
        for v in self._vehs:
            s = self.stats(v.index)
            body = " ".join(
                f"{k}={val}" for k, val in s.items() if val or k.startswith(("rx", "tx"))
            )
            lines.append(f"sysid {v.sysid}: {body}")
        tm = self.timing()
        lines.append(
            f"physics: {tm['steps']} steps, sim {tm['sim_time']:.1f} s in {tm['wall_time']:.1f} s "
            f"wall, worst lag {tm['worst_lag'] * 1000:.1f} ms, late {tm['late_steps']}, "
            f"resyncs {tm['resyncs']}, step errors {tm['step_errors']}, cpu {tm['cpu'] * 100:.0f}%"
        )
        return lines
