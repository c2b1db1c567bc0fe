"""Traffic: ADSB_VEHICLE and foreign MAVLink vehicles decoded on the link layer, the mock's
intruder reports, and the service's debounce into moving obstacles."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from gcs_bezier.frames import FleetFrame
from gcs_bezier.link.connection import MavConnection
from gcs_bezier.link.traffic import (
    ForeignVehicles,
    TrafficListener,
    TrafficReport,
    decode_adsb,
    decode_global_position,
)
from gcs_bezier.mission import Obstacle
from gcs_bezier.service.traffic import TrafficTracker, drift_threshold
from sitl_mock.traffic import Intruder, TrafficSource, parse_intruder

ORIGIN = (47.397742, 8.545594, 488.0)
ALL = (
    M.ADSB_FLAGS_VALID_COORDS
    | M.ADSB_FLAGS_VALID_ALTITUDE
    | M.ADSB_FLAGS_VALID_HEADING
    | M.ADSB_FLAGS_VALID_VELOCITY
    | M.ADSB_FLAGS_VERTICAL_VELOCITY_VALID
)


def _adsb(flags: int = ALL, **kw: object) -> M.MAVLink_adsb_vehicle_message:
    f = dict(
        ICAO_address=0x4840D6, lat=473977420, lon=85455940, altitude_type=1, altitude=500_000,
        heading=9000, hor_velocity=1000, ver_velocity=-200, callsign=b"HBABC", emitter_type=1,
        tslc=1, flags=flags, squawk=1200,
    )  # fmt: skip
    f.update(kw)
    return M.MAVLink_adsb_vehicle_message(**f)


def test_adsb_decoded_with_only_its_valid_fields() -> None:
    r = decode_adsb(_adsb(), received=10.0)
    assert r is not None and r.key == "adsb:4840D6"
    assert (r.lat, r.lon, r.alt) == (47.397742, 8.545594, 500.0)
    assert np.allclose(r.velocity, (0.0, 10.0, 2.0))  # east at 10 m/s, descending 2 m/s
    assert r.age == 1.0 and r.received == 10.0
    r = decode_adsb(_adsb(ALL & ~M.ADSB_FLAGS_VALID_HEADING))
    assert r is not None and r.velocity[:2] == (0.0, 0.0)  # a speed without a direction
    r = decode_adsb(_adsb(ALL & ~M.ADSB_FLAGS_VERTICAL_VELOCITY_VALID))
    assert r is not None and r.velocity[2] == 0.0
    r = decode_adsb(_adsb(ALL & ~M.ADSB_FLAGS_VALID_ALTITUDE))
    assert r is not None and r.alt is None  # a vertical column
    assert decode_adsb(_adsb(ALL & ~M.ADSB_FLAGS_VALID_COORDS)) is None


def test_implausible_adsb_and_positions_are_dropped() -> None:
    for bad in [
        dict(lat=950_000_000),
        dict(lon=-1_850_000_000),
        dict(lat=0, lon=0),
        dict(altitude=40_000_000),
        dict(heading=36000),
        dict(hor_velocity=50_000),  # 500 m/s
        dict(tslc=60),
        dict(ICAO_address=0x1000000),
    ]:
        assert decode_adsb(_adsb(**bad)) is None, bad
    ok = M.MAVLink_global_position_int_message(0, 473977420, 85455940, 490_000, 2000, 100, 0, 0, 0)
    r = decode_global_position(ok)
    assert r is not None and r.velocity == (1.0, 0.0, 0.0) and r.alt == 490.0
    nofix = M.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert decode_global_position(nofix) is None


def _framed(msg: object, sysid: int) -> object:
    """``msg`` packed and parsed again from ``sysid`` (as the hub receives it)."""
    enc = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return M.MAVLink(None).parse_char(msg.pack(enc))  # type: ignore[attr-defined]


def test_foreign_vehicle_needs_a_vehicle_heartbeat_and_is_not_ours() -> None:
    fv = ForeignVehicles(own={1, 2})
    pos = M.MAVLink_global_position_int_message(0, 473977420, 85455940, 490_000, 0, 0, 0, 0, 0)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
    gcs = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    assert fv.decode(_framed(pos, 42), 1.0) is None  # no HEARTBEAT yet
    assert fv.decode(_framed(gcs, 43), 1.0) is None
    assert fv.decode(_framed(pos, 43), 1.1) is None  # a ground station is no traffic
    fv.decode(_framed(hb, 42), 1.0)
    r = fv.decode(_framed(pos, 42), 2.0)
    assert r is not None and r.key == "mav:42" and r.source == 42
    assert fv.decode(_framed(pos, 42), 7.0) is None  # its HEARTBEAT is too old
    fv.decode(_framed(hb, 1), 7.0)
    assert fv.decode(_framed(pos, 1), 7.0) is None  # one of ours


def test_the_hub_hands_foreign_frames_and_the_connection_adsb_to_the_listener() -> None:
    conn = MavConnection("udpin://127.0.0.1:14999", peer_system=1)
    heard: list[TrafficReport] = []
    conn._on_data(b"", None)  # a hub without a transport, as tests feed frames
    listener = TrafficListener(heard.append, own={1})
    listener.attach(conn)
    e1 = M.MAVLink(None, srcSystem=1, srcComponent=1)
    e9 = M.MAVLink(None, srcSystem=9, srcComponent=1)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
    pos = M.MAVLink_global_position_int_message(0, 473977420, 85455940, 490_000, 0, 0, 0, 0, 0)
    conn._on_data(_adsb().pack(e1), None)  # the drone's own autopilot forwards ADS-B
    conn._on_data(hb.pack(e9) + pos.pack(e9), None)  # a drone that is not ours
    conn._on_data(pos.pack(e1), None)  # ours: no traffic
    assert [r.key for r in heard] == ["adsb:4840D6", "mav:9"]
    assert conn.stats["foreign"] == 2
    listener.close()
    conn._on_data(_adsb().pack(e1), None)
    assert len(heard) == 2


def test_the_mock_reports_its_intruder_where_it_truly_is() -> None:
    frame = FleetFrame(*ORIGIN)
    it = Intruder(icao=0x4840D6, start=(10.0, -20.0, -30.0), velocity=(3.0, 4.0, -1.0), t0=2.0)
    src = TrafficSource(ORIGIN, [it])
    r = decode_adsb(src.adsb_vehicle(it, 4.0))
    assert r is not None
    p = frame.to_ned(r.lat, r.lon, r.alt)
    assert np.allclose(p, it.position(4.0), atol=0.02)  # (16, -12, -32)
    assert np.allclose(r.velocity, (3.0, 4.0, -1.0), atol=0.01)
    spec = parse_intruder("ABCDEF:60,-5,-5:-6,0,0:10")
    assert (spec.icao, spec.start, spec.velocity, spec.appear) == (
        0xABCDEF, (60.0, -5.0, -5.0), (-6.0, 0.0, 0.0), 10.0,
    )  # fmt: skip
    assert not spec.active(9.9) and spec.active(10.0)


class _Clock:
    def __init__(self) -> None:
        self.mission: float | None = None


def _report(east: float, wall: float, v: float = 2.0, key: str = "adsb:000001") -> TrafficReport:
    lat, lon, alt = FleetFrame(*ORIGIN).to_geodetic(np.array([0.0, east, -5.0]))
    return TrafficReport(key, float(lat), float(lon), float(alt), (0.0, v, 0.0), wall)


def test_debounce_new_drifted_rate_limited_and_stale() -> None:
    clock = _Clock()
    handed: list[list[Obstacle]] = []
    said: list[str] = []
    tr = TrafficTracker(
        FleetFrame(*ORIGIN), lambda: clock.mission, handed.append, said.append,
        adsb_radius=5.0, speed_factor=2.0, interval=0.3, stale=5.0,
    )  # fmt: skip
    tr.report(_report(0.0, wall=100.0))
    assert tr.step(100.0) == [] and not handed  # the mission clock has not started
    clock.mission = 1.0
    (ob,) = tr.step(100.0)  # new: handed on, its centre moved back to mission time 0
    assert ob.id == "adsb:000001" and ob.type == "sphere" and ob.radius == 5.0
    assert ob.appear_at == 1.0 and np.allclose(ob.center_at(1.0), (0.0, 0.0, -5.0), atol=1e-3)
    assert any("adsb:000001" in s and "sphere of 5 m" in s for s in said)
    # 0.5 wall s later = 1 sim s: where the obstacle predicts it (east 2 m): not handed on
    clock.mission = 2.0
    tr.report(_report(2.0, wall=100.5))
    assert tr.step(100.5) == []
    # off the prediction by more than the threshold (0.5 m of a 5 m radius): handed on ...
    assert drift_threshold(5.0) == 0.5
    clock.mission = 2.2
    tr.report(_report(4.4 + 0.6, wall=100.6))  # predicted: 2 m/s x 2.2 s
    # ... but not sooner than 0.3 wall s after the last hand-on of any intruder
    tr.report(_report(50.0, wall=100.6, key="adsb:000002"))
    tr._last_hand_on = 100.5  # as if one was handed on 0.1 s ago
    assert tr.step(100.6) == []
    clock.mission = 2.8
    out = tr.step(100.9)
    assert {o.id for o in out} == {"adsb:000001", "adsb:000002"} and len(handed) == 2
    # silent for more than 5 sim s (2.5 wall s): stale, said once
    tr.step(103.2)
    tr.step(103.3)
    assert sum("adsb:000001: no report" in s for s in said) == 1
    tr.report(_report(10.0, wall=103.4))
    assert said[-1] == "traffic: adsb:000001 heard again"


def test_a_report_without_altitude_is_a_column() -> None:
    clock = _Clock()
    clock.mission = 0.0
    tr = TrafficTracker(FleetFrame(*ORIGIN), lambda: clock.mission, lambda o: None, print)
    r = _report(3.0, wall=1.0)
    r = TrafficReport(r.key, r.lat, r.lon, None, (0.0, 1.0, -4.0), r.received)
    (ob,) = tr.step(1.0) if tr.report(r) is None else []
    assert ob.type == "cylinder" and ob.velocity == (0.0, 1.0, 0.0)
    assert math.isclose(ob.center[1], 3.0, abs_tol=1e-3) and ob.radius == 10.0


def test_the_least_delayed_copy_of_a_report_is_taken() -> None:
    """The drones relay the same traffic, some copies late: a copy that waited 0.2 wall s (0.4
    sim s at 2x, 0.8 m behind at 2 m/s) moves neither the obstacle handed on nor hands it on
    again, while an on-time copy is among the reports; a real change of track still does."""
    clock = _Clock()
    handed: list[list[Obstacle]] = []
    tr = TrafficTracker(
        FleetFrame(*ORIGIN), lambda: clock.mission, handed.append, lambda s: None,
        adsb_radius=5.0, speed_factor=2.0, interval=0.3, stale=5.0,
    )  # fmt: skip
    clock.mission = 1.0
    # measured at mission time 1.0 (east 2 m): one copy on time, one 0.2 wall s late (read at
    # wall 100.2 as if measured then, at mission time 1.4)
    tr.report(_report(2.0, wall=100.0))
    tr.report(_report(2.0, wall=100.2))
    clock.mission = 1.4
    (ob,) = tr.step(100.2)
    assert np.allclose(ob.center_at(1.0), (0.0, 2.0, -5.0), atol=1e-3)  # the on-time copy's
    # the next measurement, at 2.0 (east 4 m), on time and 0.2 s late: nothing to hand on
    clock.mission = 2.0
    tr.report(_report(4.0, wall=100.5))
    tr.report(_report(4.0, wall=100.7))
    clock.mission = 2.4
    assert tr.step(100.7) == [] and len(handed) == 1
    # the late copy alone would have been handed on: 0.8 m off the prediction (0.5 m threshold)
    late = tr.intruders["adsb:000001"].latest
    assert tr.drift(tr.intruders["adsb:000001"], 2.4, 100.7, late) > drift_threshold(5.0)
    # a real change: every copy 1.5 m further east than predicted
    clock.mission = 3.0
    tr.report(_report(7.5, wall=101.0))
    tr.report(_report(7.5, wall=101.05))
    clock.mission = 3.1
    (moved,) = tr.step(101.05)
    assert np.allclose(moved.center_at(3.0), (0.0, 7.5, -5.0), atol=1e-3)
