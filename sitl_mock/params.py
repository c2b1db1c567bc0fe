"""Parameter tables of the two flavors and the PARAM_VALUE wire encoding.

PX4 encodes integer parameters *bytewise*: the int32 bits are reinterpreted as the float
``param_value`` and the type is MAV_PARAM_TYPE_INT32 (capability PARAM_ENCODE_BYTEWISE).
ArduPilot casts numerically (C_CAST): ``param_value`` is the number as a float, with the
parameter's own integer type.  Parameters are listed alphabetically (index = position).

Every parameter of the real vehicles is there, with its recorded default (``sitl_mock/data``);
the vehicle model and the behaviour read theirs by name after every PARAM_SET, so a changed
gain, limit, timeout or failsafe action applies at once.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from importlib import resources

from pymavlink.dialects.v20 import common as mavlink

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

_INT_RANGES = {
    INT8: (-(2**7), 2**7 - 1),
    INT16: (-(2**15), 2**15 - 1),
    INT32: (-(2**31), 2**31 - 1),
    mavlink.MAV_PARAM_TYPE_UINT8: (0, 2**8 - 1),
    mavlink.MAV_PARAM_TYPE_UINT16: (0, 2**16 - 1),
    mavlink.MAV_PARAM_TYPE_UINT32: (0, 2**32 - 1),
}

SYSID = "__SYSID__"  # placeholder default replaced by the vehicle's system id


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name (<= 16 chars), default value and MAV_PARAM_TYPE."""

    name: str
    default: float | int | str
    type: int


#: parameters that carry the vehicle's own system id
SYSID_PARAMS = frozenset({"MAV_SYS_ID", "MAV_SYSID"})


def load_params(flavor: str) -> tuple[ParamDef, ...]:
    """The complete parameter set a real vehicle of ``flavor`` reported (names, defaults and
    MAVLink types read with PARAM_REQUEST_LIST from PX4 v1.16.0 SITL / ArduCopter 4.7-dev
    SITL), the system-id parameters replaced by the vehicle's own."""
    name = "px4_params.json" if flavor == "px4" else "ardupilot_params.json"
    data = json.loads(resources.files("sitl_mock.data").joinpath(name).read_text())
    return tuple(
        ParamDef(key, SYSID if key in SYSID_PARAMS else value, int(ptype))
        for key, (value, ptype) in data["params"].items()
    )


PX4_PARAMS: tuple[ParamDef, ...] = load_params("px4")
ARDUPILOT_PARAMS: tuple[ParamDef, ...] = load_params("ardupilot")


def int_to_float_bytewise(value: int) -> float:
    """Reinterpret the bits of an int32 as a float32 (PX4 PARAM_VALUE encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def float_to_int_bytewise(value: float) -> int:
    """Inverse of :func:`int_to_float_bytewise`."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


class ParamTable:
    """The parameter set of one vehicle, with its wire encoding.

    ``values`` maps name -> value (int for integer types, float for REAL32).
    """

    def __init__(self, flavor: str, system_id: int) -> None:
        self.flavor = flavor
        self.bytewise = flavor == "px4"
        defs = PX4_PARAMS if self.bytewise else ARDUPILOT_PARAMS
        self.defs: dict[str, ParamDef] = {d.name: d for d in sorted(defs, key=lambda d: d.name)}
        self.names: list[str] = list(self.defs)
        self._index = {n: i for i, n in enumerate(self.names)}
        self.values: dict[str, int | float] = {}
        for d in self.defs.values():
            default = system_id if d.default == SYSID else d.default
            self.values[d.name] = float(default) if d.type == REAL32 else int(default)

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, name: str) -> int | float:
        return self.values[name]

    def index(self, name: str) -> int:
        """Index of a parameter in the list (KeyError if unknown)."""
        return self._index[name]

    def encode(self, name: str) -> float:
        """The float ``param_value`` that carries a parameter on the wire."""
        value = self.values[name]
        if self.defs[name].type == REAL32:
            return float(value)
        if self.bytewise:
            return int_to_float_bytewise(int(value))
        return float(value)

    def decode(self, name: str, wire_value: float) -> int | float:
        """The value a PARAM_SET ``param_value`` means for this parameter."""
        ptype = self.defs[name].type
        if ptype == REAL32:
            return float(wire_value)
        if self.bytewise:
            return float_to_int_bytewise(wire_value)
        if not math.isfinite(wire_value):
            raise ValueError("non-finite value for an integer parameter")
        lo, hi = _INT_RANGES.get(ptype, _INT_RANGES[INT32])
        return max(lo, min(hi, int(round(wire_value))))

    def set_wire(self, name: str, wire_value: float) -> int | float:
        """Apply a PARAM_SET value; returns the stored value."""
        value = self.decode(name, wire_value)
        self.values[name] = value
        return value

    def message(self, name: str) -> mavlink.MAVLink_param_value_message:
        """PARAM_VALUE for one parameter."""
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"),
            self.encode(name),
            self.defs[name].type,
            len(self.names),
            self._index[name],
        )
