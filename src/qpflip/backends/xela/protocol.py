"""The XELA server's websocket messages (xela_server 1.7.x): parse one, or write one (for fakes).

One JSON text message per broadcast (about 100 Hz), as documented in docs/hardware.md
("XELA uSkin server", with the sources)::

    {"message": 786, "time": 1619157045.62, "sensors": 1,
     "1": {"data": "7F3A,80C1,8012,...", "sensor": "1", "taxels": 16, "model": "uSPa44",
           "calibrated": null}}

qpflip relies on: the per-sensor entry keyed by the sensor number as a string, its ``data``
(comma-separated hex counts, x, y, z per taxel, taxels row-major from the top-left one) and its
``taxels`` count; the top-level ``message`` counter only to count gaps. ``time`` (the server's
wall clock) and ``model`` are reported, never used as the frame time. ``calibrated`` (forces in
newtons, only on calibrated sensors) is ignored: the controller works in raw counts. The first
message after connecting is ``{"message": "Welcome", ...}`` and carries no data.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeGuard

import numpy as np

from qpflip.errors import BadJSONError, BadValueError, MissingSensorError, TaxelCountError
from qpflip.tactile_frame import N_TAXELS

AXES = 3
WELCOME = "Welcome"
MAX_COUNT = 0xFFFF
_HEX = re.compile(r"[0-9A-Fa-f]{1,4}")


@dataclass(frozen=True, slots=True)
class XelaReading:
    """One sensor's part of one message.

    Attributes:
        seq: The server's message counter, or None if it sent none.
        server_time: The server's wall-clock ``time`` [s since the epoch], or None.
        model: The sensor model string (e.g. "uSPa44"), or None.
        counts: (16, 3) raw counts (x, y, z) per taxel in the server's order, all finite.
    """

    seq: int | None
    server_time: float | None
    model: str | None
    counts: np.ndarray


def parse_message(payload: str | bytes, sensor: str) -> XelaReading | None:
    """Parse one websocket message; None for the server's welcome message.

    Raises:
        XelaMessageError: a subclass saying what is wrong; the message must be dropped.
    """
    msg = _decode(payload)
    counter = msg.get("message")
    if counter == WELCOME:
        return None
    seq = counter if isinstance(counter, int) and not isinstance(counter, bool) else None
    entry = msg.get(sensor)
    if not isinstance(entry, dict):
        present = sorted(k for k in msg if k.isdigit())
        raise MissingSensorError(
            f"no entry for sensor {sensor!r} (sensors present: {present}); "
            "check the sensor number in xServ.ini",
            seq,
        )
    counts = _counts(entry, sensor, seq)
    server_time = msg.get("time")
    model = entry.get("model")
    return XelaReading(
        seq=seq,
        server_time=float(server_time) if _is_number(server_time) else None,
        model=model if isinstance(model, str) else None,
        counts=counts,
    )


def encode_message(
    seq: int, server_time: float, sensors: Mapping[str, np.ndarray], model: str = "uSPa44"
) -> str:
    """Write a message as the XELA server does: ``sensors`` maps "1", "2"... to (n, 3) counts."""
    body: dict[str, object] = {"message": seq, "time": server_time, "sensors": len(sensors)}
    for key, counts in sensors.items():
        c = np.clip(np.rint(np.asarray(counts, dtype=float)), 0, MAX_COUNT).astype(int).reshape(-1, AXES)
        body[key] = {
            "data": ",".join(f"{v:04X}" for v in c.ravel()),
            "sensor": key,
            "taxels": len(c),
            "model": model,
            "calibrated": None,
        }
    return json.dumps(body)


def welcome_message() -> str:
    """The message the server sends first on each connection (its other keys are not relied on)."""
    return json.dumps({"message": WELCOME})


def _decode(payload: str | bytes) -> dict:
    """The message as a dict, or BadJSONError."""
    try:
        msg = json.loads(payload)
    except (UnicodeDecodeError, ValueError) as exc:
        raise BadJSONError(f"not JSON: {exc} in {payload[:60]!r}") from None
    if not isinstance(msg, dict):
        raise BadJSONError(f"not a JSON object: {type(msg).__name__}")
    return msg


def _counts(entry: dict, sensor: str, seq: int | None) -> np.ndarray:
    """The (16, 3) counts of one sensor entry, from ``data`` (hex) or else ``integer`` (ints)."""
    taxels = entry.get("taxels", N_TAXELS)
    if taxels != N_TAXELS or isinstance(taxels, bool):
        raise TaxelCountError(
            f"sensor {sensor!r} reports {taxels!r} taxels; qpflip needs a 4x4 "
            "pad (16 taxels): check the sensor number and model",
            seq,
        )
    if isinstance(entry.get("data"), str):
        tokens = [tok.strip() for tok in entry["data"].split(",")]
        _check_length(len(tokens), sensor, seq)
        bad = [tok for tok in tokens if not _HEX.fullmatch(tok)]
        if bad:
            raise BadValueError(
                f"sensor {sensor!r}: {len(bad)} values are not 16-bit hex, e.g. {bad[0]!r}", seq
            )
        values = [int(tok, 16) for tok in tokens]
    elif isinstance(entry.get("integer"), list):
        values = entry["integer"]
        _check_length(len(values), sensor, seq)
        if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_COUNT for v in values):
            raise BadValueError(f"sensor {sensor!r}: 'integer' values must be 0..65535", seq)
    else:
        raise BadValueError(f"sensor {sensor!r} has no 'data' string (nor 'integer' list)", seq)
    return np.asarray(values, dtype=float).reshape(N_TAXELS, AXES)


def _check_length(n: int, sensor: str, seq: int | None) -> None:
    if n != AXES * N_TAXELS:
        raise TaxelCountError(
            f"sensor {sensor!r} sent {n} values; a 4x4 pad sends 48 (x, y, z for 16 taxels)", seq
        )


def _is_number(v: object) -> TypeGuard[int | float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
