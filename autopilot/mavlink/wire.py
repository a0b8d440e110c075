"""Small wire-level helpers shared by the MAVLink protocol services (no I/O, no clocks).

* ``new_mav`` builds the pymavlink ``MAVLink`` instance the services use as a message factory
  (``*_encode``); the lead's link shell packs the returned messages with its own instance.
* ``addressed_to`` implements the MAVLink routing rule for a component: a message is for us
  when its target system is ours or 0 (broadcast) and its target component is ours or 0
  (``MAV_COMP_ID_ALL``).
* ``float32`` rounds a Python float to IEEE-754 single precision, the precision every float
  field on the wire has, so stored values compare equal to what a client reads back.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: The dialect module the services build messages with (ArduPilot profile, MAVLink 2).
MAV = mavlink2

STATUSTEXT_MAX_CHARS = 50

_F32 = struct.Struct("<f")


def new_mav(system_id: int = 1, component_id: int = 1) -> mavlink2.MAVLink:
    """A file-less MAVLink 2 instance used only to build (``*_encode``) message objects."""
    return mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)


def float32(value: float) -> float:
    """``value`` rounded to single precision (NaN and +-inf pass through; overflow -> inf)."""
    if math.isnan(value) or math.isinf(value):
        return float(value)
    try:
        return _F32.unpack(_F32.pack(value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)


def format_float32(value: float) -> str:
    """Shortest decimal text that reads back as the same float32 ("nan", "inf" as such)."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    f = float32(value)
    if f == int(f) and abs(f) < 1e15:
        return str(int(f))
    for digits in range(6, 10):
        text = f"{f:.{digits}g}"
        if float32(float(text)) == f:
            return text
    return repr(f)


def addressed_to(msg: object, system_id: int, component_id: int) -> bool:
    """True when ``msg`` (a decoded pymavlink message) targets this system/component.

    Messages without target fields are treated as broadcast.
    """
    tsys = getattr(msg, "target_system", 0)
    tcomp = getattr(msg, "target_component", 0)
    return tsys in (0, system_id) and tcomp in (0, component_id)


def source_of(msg: object) -> tuple[int, int]:
    """(system id, component id) of the sender of a decoded message."""
    return int(msg.get_srcSystem()), int(msg.get_srcComponent())


def statustext(mav: mavlink2.MAVLink, severity: int, text: str) -> mavlink2.MAVLink_statustext_message:
    """One STATUSTEXT (MAV_SEVERITY ``severity``), text clipped to the 50 characters it holds."""
    clipped = text[:STATUSTEXT_MAX_CHARS]
    return mav.statustext_encode(severity, clipped.encode("ascii", errors="replace"))


class StatusTexter:
    """Builds STATUSTEXT messages, splitting texts over 50 characters into MAVLink 2 chunks
    (same nonzero ``id``, ``chunk_seq`` 0, 1, ...; a text that fills its last chunk exactly
    gets an empty terminating chunk).  QGroundControl reassembles chunks; other clients show
    them as consecutive lines.  Texts are clipped to ``max_chunks`` chunks."""

    def __init__(self, mav: mavlink2.MAVLink, max_chunks: int = 4) -> None:
        self.mav = mav
        self.max_chunks = max_chunks
        self._next_id = 1

    def __call__(self, severity: int, text: str) -> list[mavlink2.MAVLink_statustext_message]:
        data = text.encode("ascii", errors="replace")[:STATUSTEXT_MAX_CHARS * self.max_chunks]
        if len(data) <= STATUSTEXT_MAX_CHARS:
            return [self.mav.statustext_encode(severity, data, 0, 0)]
        text_id = self._next_id
        self._next_id = self._next_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_MAX_CHARS]
                  for i in range(0, len(data), STATUSTEXT_MAX_CHARS)]
        if len(chunks[-1]) == STATUSTEXT_MAX_CHARS:
            chunks.append(b"")
        return [self.mav.statustext_encode(severity, c, text_id, k) for k, c in enumerate(chunks)]


def join_statustexts(msgs: list) -> list[tuple[int, str]]:
    """(severity, text) of the STATUSTEXTs in ``msgs``, chunked ones reassembled."""
    out: list[tuple[int, str]] = []
    open_ids: dict[int, int] = {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if getattr(m, "id", 0) == 0:
            out.append((m.severity, m.text))
            continue
        if m.id in open_ids:
            sev, text = out[open_ids[m.id]]
            out[open_ids[m.id]] = (sev, text + m.text)
        else:
            open_ids[m.id] = len(out)
            out.append((m.severity, m.text))
    return out
