"""sitl_mock faults, measured from the ground side: loss, latency, jitter, duplicates,
reordering, outages, telemetry noise, reboot and refused arming; fault files."""

from __future__ import annotations

import asyncio
import statistics
import time
from pathlib import Path
from typing import Any

import pytest
from mock_ground import FAST, Gcs, run
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import FaultError, Faults, MockFleet, free_port_block, load_faults

M = mavlink
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


def heartbeats(gcs: Gcs, t1: float = 0.0, t2: float = 1e9) -> list[float]:
    """Sim times at which heartbeats arrived, within [t1, t2)."""
    return [t for t, m in gcs.log if m.get_type() == "HEARTBEAT" and t1 <= t < t2]


async def ping_rtts(gcs: Gcs, count: int, spacing: float) -> list[float]:
    """Send ``count`` PINGs ``spacing`` sim s apart; wall-clock round trips of those answered."""
    sent: dict[int, float] = {}
    for seq in range(count):
        sent[seq] = time.monotonic()
        gcs.mav.ping_send(int(time.time() * 1e6), seq, 0, 0)
        await gcs.fleet.sleep(spacing)
    await gcs.fleet.sleep(1.0)
    rtts = {}
    for _, m in gcs.log:
        if m.get_type() == "PING" and m.seq in sent and m.seq not in rtts:
            rtts[m.seq] = m._recv_wall - sent[m.seq]  # set by the stamping reader below
    return list(rtts.values())


class StampingGcs(Gcs):
    """Gcs that stamps each message with its wall-clock arrival time."""

    def pump(self) -> None:
        n = len(self.log)
        super().pump()
        now = time.monotonic()
        for _, m in self.log[n:]:
            m._recv_wall = now


def test_outgoing_loss_halves_heartbeats() -> None:
    async def main() -> None:
        port = free_port_block(2)
        faults = {"sysid": {1: {"loss_out": 0.5}}}
        async with MockFleet(2, speed_factor=20, base_port=port, faults=faults, **FAST) as fleet:
            async with Gcs(fleet, 0) as lossy, Gcs(fleet, 1) as clean:
                t0 = fleet.now()
                await fleet.sleep(40.0)
                t1 = fleet.now()
            # heartbeats (1 Hz) received within the sim window slept, not around it: opening
            # and closing the two links takes wall time that a busy machine stretches
            n_lossy, n_clean = (len(heartbeats(g, t0, t1)) for g in (lossy, clean))
            assert t1 - t0 - 3 <= n_clean <= t1 - t0 + 1, (n_clean, t1 - t0)
            assert 0.2 * n_clean <= n_lossy <= 0.8 * n_clean, (n_lossy, n_clean)
            s = fleet.stats(0)
            attempts = s["dropped_out"] + s["tx_msgs"]
            assert attempts > 1000
            assert 0.45 < len(lossy.log) / attempts < 0.55, s
            # the clean vehicle drops nothing itself; the OS may drop a few datagrams when a
            # loaded machine starves the reader (seen: 97.4% received at speed factor 20)
            assert fleet.stats(1).get("dropped_out", 0) == 0
            assert len(clean.log) / fleet.stats(1)["tx_msgs"] > 0.95

    run(main())


def test_incoming_loss_and_latency_measured_with_ping() -> None:
    async def main() -> None:
        port = free_port_block(3)
        faults = {
            "sysid": {
                1: {"loss_in": 0.5},
                2: {"latency": 0.1},  # each way: 0.2 s round trip at speed factor 1
                3: {"latency": 0.05, "jitter": 0.1},
            }
        }
        async with MockFleet(3, speed_factor=1, base_port=port, faults=faults, **FAST) as fleet:
            gs = [StampingGcs(fleet, i) for i in range(3)]
            for g in gs:
                await g.__aenter__()
            try:
                await asyncio.gather(*(g.wait("HEARTBEAT", timeout=3) for g in gs))
                lossy, slow, jittery = await asyncio.gather(
                    ping_rtts(gs[0], 60, 0.01), ping_rtts(gs[1], 10, 0.05),
                    ping_rtts(gs[2], 30, 0.02),
                )  # fmt: skip
            finally:
                for g in gs:
                    await g.__aexit__(None, None, None)
        assert 15 <= len(lossy) <= 45, len(lossy)
        assert max(lossy) < 0.05  # loss only, no added delay
        assert len(slow) == 10
        assert 0.19 <= min(slow) and statistics.median(slow) < 0.26, slow
        assert len(jittery) == 30
        assert min(jittery) >= 0.099 and max(jittery) <= 0.35
        assert statistics.pstdev(jittery) > 0.02  # two uniform [0, 0.1] draws: ~0.04

    run(main())


def test_duplicates_and_reordering_visible_in_sequence_numbers() -> None:
    async def main() -> None:
        port = free_port_block(1)
        faults = {"all": {"duplicate": 0.2, "reorder": 0.2}}
        async with MockFleet(1, speed_factor=10, base_port=port, faults=faults, **FAST) as fleet:
            async with Gcs(fleet, 0) as gcs:
                gcs.stream(lambda t: (0.0, 0.0, -1.0), rate=20)  # make the vehicle answer
                await fleet.sleep(20.0)
            seqs = [m.get_seq() for _, m in gcs.log]
            dup = sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if a == b)
            back = sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if 0 < (a - b) % 256 < 128)
            s = fleet.stats(0)
        assert len(seqs) > 100
        assert dup > 0.05 * len(seqs) and s["duplicated"] > 0
        assert back > 0.05 * len(seqs) and s["reordered"] > 0

    run(main())


def test_outage_window_silences_both_directions() -> None:
    async def main() -> None:
        port = free_port_block(1)
        faults = {"sysid": {1: {"outages": [[4.0, 9.0]]}}}
        async with MockFleet(1, speed_factor=10, base_port=port, faults=faults, **FAST) as fleet:
            async with Gcs(fleet, 0) as gcs:
                await fleet.sleep(6.0)
                gcs.mav.ping_send(0, 5, 0, 0)  # during the outage: never answered
                await fleet.sleep(7.0)
                gcs.mav.ping_send(0, 6, 0, 0)  # after: answered
                await gcs.wait("PING", lambda m: m.seq == 6, timeout=2)
            hb = heartbeats(gcs)
            pings = [m.seq for _, m in gcs.log if m.get_type() == "PING"]
        assert heartbeats(gcs, 1.0, 4.0) and heartbeats(gcs, 9.2, 13.0)
        inside = [t for t in hb if 4.02 < t < 8.98]
        assert not inside, inside
        assert pings == [6]
        s = fleet.stats(0)
        assert s["silent_in"] >= 1 and s["silent_out"] > 10

    run(main())


def test_telemetry_noise_on_positions() -> None:
    async def main() -> None:
        port = free_port_block(2)
        faults = {"sysid": {1: {"noise_pos": 0.5}}}
        async with MockFleet(2, speed_factor=10, base_port=port, faults=faults, **FAST) as fleet:
            async with Gcs(fleet, 0) as noisy, Gcs(fleet, 1) as clean:
                await fleet.sleep(8.0)
        xs = [m.x for _, m in noisy.log if m.get_type() == "LOCAL_POSITION_NED"]
        xc = [m.x for _, m in clean.log if m.get_type() == "LOCAL_POSITION_NED"]
        assert len(xs) > 20 and len(xc) > 20
        assert 0.3 < statistics.pstdev(xs) < 0.7
        assert statistics.pstdev(xc) < 0.05

    run(main())


def test_reboot_silent_then_back_disarmed_with_new_boot_time() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=10, base_port=port, **FAST) as fleet:
            async with Gcs(fleet, 0) as gcs:
                await gcs.wait("LOCAL_POSITION_NED", timeout=10)
                await fleet.sleep(2.0)
                res = await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                assert res == M.MAV_RESULT_ACCEPTED
                await gcs.heartbeat(lambda m: m.base_mode & ARMED, 3)
                before = await gcs.wait("ATTITUDE", timeout=3)
                t_reboot = fleet.now()
                fleet.reboot(0, down=3.0)
                hb = await gcs.heartbeat(lambda m: True, timeout=10)
                t_back = fleet.now()
                after = await gcs.wait("ATTITUDE", timeout=5)
            assert 2.9 <= t_back - t_reboot <= 4.2
            assert not hb.base_mode & ARMED
            assert after.time_boot_ms < before.time_boot_ms
            assert after.time_boot_ms < 2000
            gap = [t for t, _ in gcs.log if t_reboot + 0.05 < t < t_reboot + 2.95]
            assert not gap

    run(main())


def test_refuse_arm_from_file_and_at_runtime(tmp_path: Path) -> None:
    path = tmp_path / "faults.yaml"
    path.write_text("sysid:\n  1:\n    refuse_arm: true\n")

    async def main() -> None:
        port = free_port_block(2)
        async with MockFleet(2, speed_factor=10, base_port=port, faults=path, **FAST) as fleet:
            async with Gcs(fleet, 0) as gcs, Gcs(fleet, 1) as other:
                await gcs.wait("LOCAL_POSITION_NED", timeout=10)
                await other.wait("LOCAL_POSITION_NED", timeout=10)
                await fleet.sleep(2.0)
                res = await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                assert res != M.MAV_RESULT_ACCEPTED
                await fleet.sleep(1.5)
                assert not gcs.armed()
                fleet.faults(1).refuse_arm = True  # runtime, on the other vehicle
                res = await other.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                assert res != M.MAV_RESULT_ACCEPTED
                fleet.faults(0).refuse_arm = False
                res = await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                assert res == M.MAV_RESULT_ACCEPTED

    run(main())


def test_runtime_loss_change_applies_immediately() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=20, base_port=port, **FAST) as fleet:
            async with Gcs(fleet, 0) as gcs:
                await fleet.sleep(10.0)
                t = fleet.now()
                fleet.faults(0).loss_out = 1.0
                await fleet.sleep(10.0)
                t2 = fleet.now()
                fleet.faults(0).loss_out = 0.0
                await fleet.sleep(5.0)
        assert heartbeats(gcs, 0, t)
        assert not heartbeats(gcs, t + 0.1, t2)
        assert heartbeats(gcs, t2 + 0.1)

    run(main())


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"all": {"loss": 2}}, "probability"),
        ({"all": {"lag": 1}}, "unknown fault key"),
        ({"sysid": {9: {"loss": 0.1}}}, "no vehicle"),
        ({"sysid": {1: {"outages": [[5, 1]]}}}, "t1 < t2"),
        ({"vehicles": {}}, "top-level"),
    ],
)
def test_bad_fault_specs_rejected(spec: dict[str, Any], message: str) -> None:
    with pytest.raises(FaultError, match=message):
        load_faults(spec, 2)


def test_fault_draws_deterministic_given_seed() -> None:
    a, b = load_faults({"all": {"loss": 0.3}}, 2, seed=5), load_faults({"all": {"loss": 0.3}}, 2, 5)
    draws = [[f.rng_out.random() for _ in range(20)] for f in (a[0], b[0], a[1])]
    assert draws[0] == draws[1] != draws[2]
    f = Faults()
    f.outage(1, 2)
    assert f.in_outage(1.5) and not f.in_outage(2.0)
