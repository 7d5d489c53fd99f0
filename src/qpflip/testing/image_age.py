"""The image age through the rig rehearsal: the stand-in's renderings matched by stamp with the
frames ``qpflip run --frame-log`` took (docs/hardware.md, "Image age through the rehearsal").

The stand-in writes ``stand_in_frames.csv`` (:meth:`~qpflip.testing.rig.RigStandIn.frame_timing`:
stamp, the scene's time on the fake controller's clock, and when the scene was fetched, the
JPEG encoded and first sent, ``time.monotonic``); the run writes ``run_frames.csv``
(:class:`~qpflip.app.rig_camera.FrameLog`: stamp, arrival, and when the controller's cycle took
the frame, on the controller's clock and ``time.monotonic``). Both processes run on one host, so
their ``time.monotonic`` readings compare directly; the controller's clock is the fake
controller's (``OffsetClock`` synced to the RTDE timestamp), so ``taken - scene_t`` is the age
of the scene a frame showed when the controller used it.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def write_rows(path: str | Path, rows: Sequence[Mapping[str, object]]) -> Path:
    """Write dict rows as CSV (header from the first row; an empty file for no rows)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        if rows:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for row in rows:
                w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return path


def read_rows(path: str | Path) -> list[dict[str, str]]:
    """The rows of a CSV written by :func:`write_rows` or ``--frame-log`` ([] if missing)."""
    path = Path(path)
    if not path.exists():
        return []
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _f(v: object) -> float:
    return math.nan if v in (None, "") else float(v)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class Spread:
    """Median, 95th percentile and maximum of a set of values (NaN when empty)."""

    n: int
    median: float
    p95: float
    max: float

    @classmethod
    def of(cls, values: Iterable[float]) -> Spread:
        """The spread of the finite ``values``."""
        a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
        if a.size == 0:
            return cls(0, math.nan, math.nan, math.nan)
        return cls(int(a.size), float(np.median(a)), float(np.percentile(a, 95)), float(a.max()))

    def ms(self) -> str:
        """``median / p95 / max`` in ms."""
        return f"{1e3 * self.median:.1f} / {1e3 * self.p95:.1f} / {1e3 * self.max:.1f}"


@dataclass(frozen=True, slots=True)
class ImageAge:
    """What :func:`image_age` found, over the frames rendered while the page was lifted; the
    spreads and ``fps_arrived`` over the frames a controller cycle took.

    Attributes:
        rendered: Renderings of the lifted page (until the stand-in closed, after the run too).
        arrived: Of those, frames that reached the run's reader thread (by stamp).
        taken: Of those, frames a controller cycle took.
        fps_rendered: Rendering rate over the lifted span [1/s].
        fps_arrived: Arrival rate of the frames taken [1/s].
        age: ``taken - scene_t``: the scene's age when the controller took the frame [s].
        age_at_arrival: ``t - scene_t``: the scene's age when the frame arrived (``t`` is the
            OpenCV source's arrival stamp) [s].
        scene_to_encoded: Fetching the scene, rendering and JPEG (wall) [s].
        encoded_to_sent: JPEG ready to its last byte written to the client socket [s].
        sent_to_arrival: Socket, FFmpeg demux + decode, the reader thread [s].
        arrival_to_taken: Waiting for the controller's next cycle [s].
        clock_offset: Median of ``scene_wall - scene_t``: the fake's clock against
            ``time.monotonic`` (constant when the fake keeps real time) [s].
        clock_drift: Spread of that offset (max - min) over the lifted span [s].
    """

    rendered: int
    arrived: int
    taken: int
    fps_rendered: float
    fps_arrived: float
    age: Spread
    age_at_arrival: Spread
    scene_to_encoded: Spread
    encoded_to_sent: Spread
    sent_to_arrival: Spread
    arrival_to_taken: Spread
    clock_offset: float
    clock_drift: float


def _rate(times: list[float]) -> float:
    if len(times) < 2 or times[-1] <= times[0]:
        return math.nan
    return (len(times) - 1) / (times[-1] - times[0])


def image_age(stand_in: Sequence[Mapping[str, str]], frames: Sequence[Mapping[str, str]]) -> ImageAge:
    """Match the stand-in's renderings of the lifted page with the run's frames by stamp.

    A stamp seen twice by the run (the stand-in resent a rendering) counts once, at its first
    arrival. Stamps repeat modulo 2^16 (36 min at 30 fps): longer runs would need unwrapping.
    """
    lifted = [r for r in stand_in if str(r.get("separated")) in ("True", "true", "1")]
    by_stamp: dict[int, Mapping[str, str]] = {int(r["stamp"]): r for r in lifted}
    first: dict[int, Mapping[str, str]] = {}
    for f in frames:
        if f.get("stamp") not in (None, "") and int(f["stamp"]) in by_stamp:
            first.setdefault(int(f["stamp"]), f)
    offsets = [_f(r["scene_wall"]) - _f(r["scene_t"]) for r in lifted]
    age, at_arrival, render, send, transport, wait = [], [], [], [], [], []
    taken = 0
    for stamp, f in first.items():
        if f.get("taken") in (None, ""):
            continue  # replaced before a cycle took it, or arrived after the run
        r = by_stamp[stamp]
        taken += 1
        render.append(_f(r["encoded"]) - _f(r["scene_wall"]))
        send.append(_f(r["sent"]) - _f(r["encoded"]))
        transport.append(_f(f["arrival_mono"]) - _f(r["sent"]))
        at_arrival.append(_f(f["t"]) - _f(r["scene_t"]))
        age.append(_f(f["taken"]) - _f(r["scene_t"]))
        wait.append(_f(f["taken_mono"]) - _f(f["arrival_mono"]))
    arrivals = sorted(_f(f["arrival_mono"]) for f in first.values() if f.get("taken") not in (None, ""))
    off = np.asarray([o for o in offsets if math.isfinite(o)], dtype=float)
    return ImageAge(
        rendered=len(lifted),
        arrived=len(first),
        taken=taken,
        fps_rendered=_rate(sorted(_f(r["encoded"]) for r in lifted)),
        fps_arrived=_rate(arrivals),
        age=Spread.of(age),
        age_at_arrival=Spread.of(at_arrival),
        scene_to_encoded=Spread.of(render),
        encoded_to_sent=Spread.of(send),
        sent_to_arrival=Spread.of(transport),
        arrival_to_taken=Spread.of(wait),
        clock_offset=float(np.median(off)) if off.size else math.nan,
        clock_drift=float(off.max() - off.min()) if off.size else math.nan,
    )
