"""MAVLink 2 signing in sitl_mock, seen by raw pymavlink on loopback: signed both ways with the
right key, unsigned or wrongly signed commands dropped and counted, replays refused, key
formats identical to gcs_bezier's, and the ``--signing-key-file`` command line option."""

from __future__ import annotations

import hashlib
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from mock_ground import FAST, ROOT, Gcs, ThreadedFleet, arm_when_ready, mock_cli, run
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_bezier.link import parse_signing_key as ground_parse_signing_key
from sitl_mock import (
    FleetError,
    MockFleet,
    SigningError,
    free_port_block,
    parse_signing_key,
    read_signing_key_file,
)

M = mavlink
KEY = hashlib.sha256(b"sitl_mock signing test").digest()
WRONG_KEY = hashlib.sha256(b"not the vehicle's key").digest()
_SIGNED_FLAG = M.MAVLINK_IFLAG_SIGNED


def signed_on_wire(m: Any) -> bool:
    """The frame carries a signature block (whether or not the receiver could check it)."""
    buf = m.get_msgbuf()
    return buf[0] == M.PROTOCOL_MARKER_V2 and bool(buf[2] & _SIGNED_FLAG)


def setup_signing(conn: Any, key: bytes, accept_anything: bool = False) -> None:
    """Sign what a mavutil connection sends and check what it receives; with
    ``accept_anything`` it also takes frames whose signature it cannot verify."""
    # mavutil starts in MAVLink 1 and replaces its codec (and so its signing state) when the
    # first MAVLink 2 frame arrives: switch now, then set the key.
    conn.auto_mavlink_version(bytes([M.PROTOCOL_MARKER_V2]))
    assert conn.WIRE_PROTOCOL_VERSION == "2.0"
    cb = (lambda _mav, _msg_id: True) if accept_anything else None
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=cb, link_id=1)


def with_key(gcs: Gcs, key: bytes, accept_anything: bool = False) -> Gcs:
    """The test ground station with signing (see setup_signing)."""
    setup_signing(gcs.conn, key, accept_anything)
    return gcs


def request_version(gcs: Gcs) -> None:
    """COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION), no waiting."""
    gcs.mav.command_long_send(
        gcs.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
        0, 0, 0, 0, 0, 0,
    )  # fmt: skip


# ---------------------------------------------------------------------------- same key


@pytest.mark.parametrize(("flavor", "transport"), [("px4", "udp"), ("ardupilot", "tcp")])
def test_same_key_signed_heartbeats_and_commands_acknowledged(flavor: str, transport: str) -> None:
    async def main() -> None:
        port = free_port_block(1, step=10)
        async with MockFleet(
            1, flavor=flavor, transport=transport, speed_factor=8, base_port=port,
            signing_key=KEY, **FAST,
        ) as fleet:  # fmt: skip
            async with with_key(Gcs(fleet, 0), KEY) as gcs:
                hb = await gcs.heartbeat(lambda m: True)
                assert hb.get_signed(), "the ground verified no signature on HEARTBEAT"
                res = await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148)
                assert res == M.MAV_RESULT_ACCEPTED
                # AUTOPILOT_VERSION goes out right behind the COMMAND_ACK.
                ver = await fleet.wait_for(lambda: gcs.last.get("AUTOPILOT_VERSION"), 3)
                assert ver.get_signed()
                if flavor == "px4":
                    await gcs.wait("LOCAL_POSITION_NED", timeout=10)
                    await arm_when_ready(gcs)
                # Everything the ground heard carried a signature it verified.
                assert gcs.log and all(m.get_signed() for _, m in gcs.log)
                assert gcs.conn.mav.signing.badsig_count == 0
            s = fleet.stats(0)
            assert s["commands"] >= 1 and s["rx_msgs"] >= 2
            assert s["unsigned_dropped"] == 0 and s["bad_signature"] == 0, s
            assert s["handler_errors"] == 0

    run(main())


# ---------------------------------------------------------------------------- no key


def test_ground_without_key_hears_signed_stream_but_commands_are_dropped() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(
            1, speed_factor=8, base_port=port, signing_key="correct horse battery staple", **FAST
        ) as fleet:
            async with Gcs(fleet, 0) as gcs:  # no key: sends unsigned, checks nothing
                hb = await gcs.heartbeat(lambda m: True)
                assert signed_on_wire(hb) and not hb.get_signed()
                before = fleet.stats(0)["unsigned_dropped"]
                with pytest.raises(TimeoutError):
                    await gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=2.0)
                with pytest.raises(TimeoutError):
                    await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148, timeout=1.0)
                s = fleet.stats(0)
                assert s["unsigned_dropped"] >= before + 2, s
                assert s["commands"] == 0 and s["rx"] == 0, "the vehicle logic saw a message"
                assert not gcs.armed()

                # RADIO_STATUS is accepted unsigned (MAVLink spec, PX4 and ArduPilot).
                gcs.mav.radio_status_send(200, 190, 90, 40, 30, 0, 0)
                await fleet.wait_for(lambda: fleet.stats(0)["unsigned_accepted"] >= 1, 5)
                s = fleet.stats(0)
                assert s["rx_msgs"] == 1 and s["rx"] == 1, s
                assert s["bad_signature"] == 0

    run(main())


# ---------------------------------------------------------------------------- wrong key


@pytest.mark.parametrize(("flavor", "transport"), [("px4", "udp"), ("ardupilot", "tcp")])
def test_wrong_key_commands_dropped_as_bad_signature(flavor: str, transport: str) -> None:
    async def main() -> None:
        port = free_port_block(1, step=10)
        async with MockFleet(
            1, flavor=flavor, transport=transport, speed_factor=8, base_port=port,
            signing_key=KEY, **FAST,
        ) as fleet:  # fmt: skip
            # The ground signs with the wrong key but listens to anything, so that a
            # COMMAND_ACK, had the vehicle sent one, would be seen.
            async with with_key(Gcs(fleet, 0), WRONG_KEY, accept_anything=True) as gcs:
                hb = await gcs.heartbeat(lambda m: True)
                assert signed_on_wire(hb) and not hb.get_signed()
                assert gcs.conn.mav.signing.badsig_count > 0  # our key does not verify it
                before = fleet.stats(0)["bad_signature"]
                with pytest.raises(TimeoutError):
                    await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148, timeout=2.0)
                assert not any(m.get_type() == "AUTOPILOT_VERSION" for _, m in gcs.log)
                s = fleet.stats(0)
                assert s["bad_signature"] >= before + 1, s
                assert s["commands"] == 0 and s["rx_msgs"] == 0, s
                assert s["unsigned_dropped"] == 0

    run(main())


# ---------------------------------------------------------------------------- raw frames


def _signer(key: bytes, link_id: int = 2) -> Any:
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    enc.signing.secret_key = key
    enc.signing.link_id = link_id
    enc.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    enc.signing.sign_outgoing = True
    return enc


def _pings(ground: socket.socket, parser: Any, wall: float) -> list[Any]:
    """PING replies received within ``wall`` seconds."""
    out = []
    end = time.monotonic() + wall
    while time.monotonic() < end:
        try:
            data, _ = ground.recvfrom(4096)
        except TimeoutError:
            continue
        out += [m for m in parser.parse_buffer(data) or [] if m.get_type() == "PING"]
    return out


def test_replayed_unsigned_and_mavlink1_frames_are_refused() -> None:
    port = free_port_block(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground:
        ground.bind(("127.0.0.1", port))
        ground.settimeout(0.05)
        with ThreadedFleet(n=1, speed_factor=4, base_port=port, signing_key=KEY, **FAST) as tf:
            fleet = tf.fleet
            assert fleet is not None
            ground.settimeout(5)
            _, addr = ground.recvfrom(4096)
            ground.settimeout(0.05)
            parser = M.MAVLink(None)
            parser.robust_parsing = True
            parser.signing.secret_key = KEY  # checks the vehicle's signatures

            good = M.MAVLink_ping_message(1, 11, 0, 0).pack(_signer(KEY))
            ground.sendto(good, addr)
            ground.sendto(good, addr)  # the same frame again: a replay
            plain = M.MAVLink(None, srcSystem=255, srcComponent=190)
            ground.sendto(M.MAVLink_ping_message(1, 12, 0, 0).pack(plain), addr)
            v1 = M.MAVLink_ping_message(1, 13, 0, 0).pack(plain, force_mavlink1=True)
            ground.sendto(v1, addr)
            ground.sendto(M.MAVLink_ping_message(1, 14, 0, 0).pack(_signer(WRONG_KEY)), addr)

            replies = _pings(ground, parser, 1.0)
            assert [m.seq for m in replies] == [11], replies
            assert replies[0].get_signed()
            s = fleet.stats(0)
            assert s["bad_signature"] == 2, s  # the replay and the wrong key
            assert s["unsigned_dropped"] == 2, s  # MAVLink 2 unsigned and MAVLink 1
            assert s["rx_msgs"] == 1 and s["unsigned_accepted"] == 0, s


def test_reboot_keeps_signing_with_fresh_timestamps() -> None:
    async def main() -> None:
        port = free_port_block(1)
        async with MockFleet(1, speed_factor=8, base_port=port, signing_key=KEY, **FAST) as fleet:
            async with with_key(Gcs(fleet, 0), KEY) as gcs:
                await gcs.heartbeat(lambda m: True)
                fleet.reboot(0, down=1.0)
                await fleet.wait_for(lambda: fleet.vehicles[0].stats["reboots"] == 1, 10)
                hb = await gcs.heartbeat(lambda m: True)
                assert hb.get_signed()  # not taken for a replay by the ground
                res = await gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148)
                assert res == M.MAV_RESULT_ACCEPTED
            assert fleet.stats(0)["bad_signature"] == 0

    run(main())


# ---------------------------------------------------------------------------- key formats


@pytest.mark.parametrize(
    "value",
    [
        KEY,
        bytearray(KEY),
        KEY.hex(),
        KEY.hex().upper(),
        f"  {KEY.hex()}\n",
        "correct horse battery staple",
        "  correct horse battery staple \n",
        "x" * 64,  # 64 characters, not hex: a passphrase
        "pässwörd",
    ],
)
def test_key_formats_match_gcs_bezier(value: bytes | str) -> None:
    key = parse_signing_key(value)
    assert len(key) == 32
    assert key == ground_parse_signing_key(value)


def test_key_format_values() -> None:
    assert parse_signing_key(KEY.hex()) == KEY
    assert parse_signing_key(" secret ") == hashlib.sha256(b"secret").digest()
    for bad in (b"", b"x" * 31, b"x" * 33, "", " \n\t"):
        with pytest.raises(SigningError):
            parse_signing_key(bad)
    with pytest.raises(FleetError, match="32 bytes"):
        MockFleet(1, signing_key=b"short")
    assert MockFleet(1, signing_key=KEY.hex()).signing_key == KEY
    assert MockFleet(1).signing_key is None


def test_key_files(tmp_path: Path) -> None:
    raw = tmp_path / "raw.bin"
    raw.write_bytes(KEY)
    assert read_signing_key_file(raw) == KEY
    hexf = tmp_path / "hex.txt"
    hexf.write_text(KEY.hex() + "\n")
    assert read_signing_key_file(hexf) == KEY
    phrase = tmp_path / "phrase.txt"
    phrase.write_text("\n  correct horse battery staple  \n")
    assert read_signing_key_file(phrase) == ground_parse_signing_key("correct horse battery staple")
    for name, data in (("empty", b""), ("blank", b" \n\n"), ("binary", b"\xff\xfe" * 20)):
        f = tmp_path / name
        f.write_bytes(data)
        with pytest.raises(SigningError, match=name if name != "blank" else "empty"):
            read_signing_key_file(f)
    with pytest.raises(SigningError, match="cannot read"):
        read_signing_key_file(tmp_path / "missing")


# ---------------------------------------------------------------------------- command line


@pytest.mark.parametrize("content", [None, b"", b"   \n", b"\xff" * 40])
def test_cli_rejects_bad_key_file_exit_2(tmp_path: Path, content: bytes | None) -> None:
    f = tmp_path / "key"
    if content is not None:
        f.write_bytes(content)
    r = mock_cli("--signing-key-file", str(f))
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "signing key file" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_cli_signs_with_key_file(tmp_path: Path) -> None:
    f = tmp_path / "key.txt"
    f.write_text("correct horse battery staple\n")
    key = ground_parse_signing_key("correct horse battery staple")
    port = free_port_block(1)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock", "--base-port", str(port), "--signing-key-file",
         str(f), "--duration", "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert "signing on" in first, first
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
        try:
            setup_signing(conn, key)
            hb = conn.wait_heartbeat(timeout=5)
            assert hb is not None and hb.get_signed()
        finally:
            conn.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "passphrase" not in out + first and "correct horse" not in out + first
