"""A mock autopilot stepped by hand, without sockets (not a test module): the rules tests
drive its state machine frame by frame at the physics step DT."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from sitl_mock.autopilot import Autopilot, VehicleConfig

DT = 0.004
PVA = 0b110000000000  # 3072: position + velocity + acceleration, as recorded


class Sim:
    """One vehicle (PX4 unless ``flavor``), a ground station (255/190) sending a 1 Hz HEARTBEAT,
    a sim clock."""

    def __init__(self, flavor: str = "px4", **kw: object) -> None:
        self.ap = Autopilot(VehicleConfig(index=0, flavor=flavor, **kw))
        self.t = 0.0
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.vmav = M.MAVLink(None, srcSystem=self.ap.system_id, srcComponent=1)
        self.out: list = []  # (t, msg): everything the vehicle produced
        self._next_gcs_hb = 0.0

    def rt(self, msgs: list) -> list:
        out = []
        for m in msgs:
            parsed = M.MAVLink(None).parse_buffer(m.pack(self.vmav))
            assert parsed is not None and len(parsed) == 1
            out.append(parsed[0])
        self.out += [(self.t, m) for m in out]
        return out

    def send(self, msg) -> list:
        parsed = M.MAVLink(None).parse_buffer(msg.pack(self.gcs))[0]
        return self.rt(self.ap.handle(parsed, self.t))

    def cmd(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        replies = self.send(M.MAVLink_command_long_message(self.ap.system_id, 1, command, 0, *p))
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK" and r.command == command]
        assert acks, f"no COMMAND_ACK for command {command}"
        return acks[0].result

    def set_mode(self, main: int, sub: int = 0) -> int:
        return self.cmd(M.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def offboard(self) -> int:
        return self.set_mode(6)

    def arm(self) -> int:
        return self.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def setpoint(self, pos=(0.0, 0.0, -5.0), mask: int = PVA) -> None:
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                int(self.t * 1000), self.ap.system_id, 1, 1, mask, *pos, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )

    def hold_here(self) -> None:
        p = self.ap.position
        self.setpoint((p[0], p[1], p[2]))

    def run(self, seconds: float, sp=None, rate: float = 20.0, until=None, dt: float = DT) -> bool:
        every = max(1, round(1.0 / (rate * dt)))
        for k in range(int(round(seconds / dt))):
            self.t += dt
            if self.t + 1e-9 >= self._next_gcs_hb:
                self._next_gcs_hb += 1.0
                self.send(
                    M.MAVLink_heartbeat_message(
                        M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
                    )
                )
            if sp is not None and k % every == 0:
                sp()
            self.rt(self.ap.step(dt, self.t))
            self.rt(self.ap.telemetry(self.t))
            if until is not None and until():
                return True
        return False

    def hb(self):
        return self.rt([self.ap.heartbeat()])[-1]

    def text_times(self, text: str, since: float = -1.0) -> list[float]:
        return [
            t
            for t, m in self.out
            if m.get_type() == "STATUSTEXT" and t >= since and m.text.strip() == text
        ]

    def texts(self, since: float = -1.0) -> list[str]:
        return [m.text.strip() for t, m in self.out if m.get_type() == "STATUSTEXT" and t >= since]
