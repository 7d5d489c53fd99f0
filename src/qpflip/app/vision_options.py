"""Vision settings of the rig commands (``qpflip markers``, ``qpflip run --camera``): command-line
options and a ``[camera]`` / ``[vision]`` TOML file, turned into a
:class:`~qpflip.vision.shape_features.VisionConfig`, plus the region-of-interest shape sensor.

The file (``--vision-config FILE``; every key optional, the command line wins)::

    [camera]
    spec = "realsense:640x480@30"       # the default of --camera
    [vision]
    spine_end = [142.3, 417.7]          # or "left" / "right" / "top" / "bottom"
    hsv = [[0, 90, 40, 10, 255, 255], [170, 90, 40, 179, 255, 255]]   # H S V low, H S V high
    markers = 7                          # expected count
    min_markers = 5
    min_area_px = 20.0
    max_area_px = 2000.0
    min_circularity = 0.6
    downscale = 4
    roi = [0, 0, 640, 480]               # x, y, width, height [px]; pixels outside are ignored
"""

from __future__ import annotations

import argparse
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.errors import ConfigError
from qpflip.vision.markers import HsvRange, MarkerConfig
from qpflip.vision.sensor import ShapeSensor, TimedShape
from qpflip.vision.shape_features import VisionConfig

_SIDES = ("left", "right", "top", "bottom")
_VISION_KEYS = {
    "spine_end",
    "hsv",
    "markers",
    "min_markers",
    "min_area_px",
    "max_area_px",
    "min_circularity",
    "downscale",
    "roi",
}


@dataclass(frozen=True, slots=True)
class VisionSettings:
    """What the vision options resolve to.

    Attributes:
        vision: Detection, fit and acceptance settings.
        roi: (x, y, width, height) [px] outside which pixels are ignored, or None.
        camera: The ``[camera] spec`` of the file, or None.
    """

    vision: VisionConfig
    roi: tuple[int, int, int, int] | None = None
    camera: str | None = None


def parse_spine_end(text: str) -> str | tuple[float, float]:
    """``left``/``right``/``top``/``bottom`` or ``X,Y`` [px].

    Raises:
        ConfigError: anything else.
    """
    t = text.strip().lower()
    if t in _SIDES:
        return t
    try:
        x, y = (float(v) for v in t.split(","))
    except ValueError:
        raise ConfigError(
            f"spine end {text!r}: give left, right, top, bottom or the spine's pixel as X,Y "
            "(e.g. 142.3,417.7)"
        ) from None
    return (x, y)


def parse_hsv(text: str) -> HsvRange:
    """``H,S,V:H,S,V`` (inclusive OpenCV HSV box: H 0..179, S and V 0..255).

    Raises:
        ConfigError: not six integers in range, or a low bound above its high bound.
    """
    try:
        lo, hi = text.split(":")
        low = tuple(int(v) for v in lo.split(","))
        high = tuple(int(v) for v in hi.split(","))
    except ValueError:
        raise ConfigError(f"HSV range {text!r}: expected H,S,V:H,S,V, e.g. 0,90,40:10,255,255") from None
    return _hsv_range(low, high, text)


def _hsv_range(low: tuple[int, ...], high: tuple[int, ...], what: object) -> HsvRange:
    if len(low) != 3 or len(high) != 3:
        raise ConfigError(f"HSV range {what!r}: three values (H, S, V) for each bound, as H,S,V:H,S,V")
    tops = (179, 255, 255)
    for a, b, top in zip(low, high, tops):
        if not (0 <= a <= b <= top):
            raise ConfigError(
                f"HSV range {what!r}: need 0 <= low <= high with H <= 179, S, V <= 255 (OpenCV's HSV); "
                "red wraps around 0: give two ranges"
            )
    return HsvRange((low[0], low[1], low[2]), (high[0], high[1], high[2]))


def parse_pair(text: str, what: str) -> tuple[float, float]:
    """``A,B`` as two floats (e.g. ``--shape-target 183.198,780``).

    Raises:
        ConfigError: not two numbers.
    """
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{what} {text!r}: expected two numbers A,B") from None
    return a, b


def add_vision_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--vision-config``, ``--spine-end``, ``--hsv``, ``--markers``, ``--min-area``,
    ``--max-area``, ``--min-circularity`` and ``--roi`` to a command."""
    g = parser.add_argument_group("vision (markers on the page edge; docs/vision.md)")
    g.add_argument(
        "--vision-config", type=Path, default=None, metavar="FILE", help="[camera]/[vision] TOML file"
    )
    g.add_argument(
        "--spine-end",
        default=None,
        metavar="SIDE|X,Y",
        help="where the spine is in the image: left/right/top/bottom or its pixel X,Y (default left)",
    )
    g.add_argument(
        "--hsv",
        action="append",
        default=None,
        metavar="H,S,V:H,S,V",
        help="marker colour range (repeat for several; default: red, 0-10 and 170-179)",
    )
    g.add_argument("--markers", type=int, default=None, metavar="N", help="markers on the page (default 7)")
    g.add_argument(
        "--min-area", type=float, default=None, metavar="PX2", help="smallest marker area (default 20)"
    )
    g.add_argument(
        "--max-area", type=float, default=None, metavar="PX2", help="largest marker area (default 2000)"
    )
    g.add_argument(
        "--min-circularity", type=float, default=None, metavar="C", help="4 pi A / P^2 floor (default 0.6)"
    )
    g.add_argument("--roi", default=None, metavar="X,Y,W,H", help="only look inside this rectangle [px]")


def _file_settings(path: Path | None) -> tuple[dict[str, Any], str | None]:
    if path is None:
        return {}, None
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"vision config {path}: {exc}") from None
    unknown = set(data) - {"camera", "vision"}
    vision = dict(data.get("vision", {}))
    camera = dict(data.get("camera", {}))
    bad = sorted(unknown | (set(vision) - _VISION_KEYS) | {f"camera.{k}" for k in set(camera) - {"spec"}})
    if bad:
        raise ConfigError(
            f"vision config {path}: unknown key(s) {bad}; known: [camera] spec, "
            f"[vision] {sorted(_VISION_KEYS)}"
        )
    spec = camera.get("spec")
    return vision, None if spec is None else str(spec)


def vision_settings(
    args: argparse.Namespace, spine_default: str | tuple[float, float] = "left"
) -> VisionSettings:
    """Resolve the vision options of a command (file first, then the command line).

    Raises:
        ConfigError: a bad value, with what to give instead.
    """
    file, camera = _file_settings(getattr(args, "vision_config", None))
    m = MarkerConfig()
    spine: str | tuple[float, float] = spine_default
    if "spine_end" in file:
        v = file["spine_end"]
        spine = parse_spine_end(v if isinstance(v, str) else ",".join(str(x) for x in v))
    if args.spine_end is not None:
        spine = parse_spine_end(args.spine_end)
    ranges = m.hsv_ranges
    if "hsv" in file:
        ranges = tuple(_hsv_range(tuple(r[:3]), tuple(r[3:]), r) for r in file["hsv"])
    if args.hsv:
        ranges = tuple(parse_hsv(h) for h in args.hsv)
    count = args.markers if args.markers is not None else int(file.get("markers", m.expected_count))
    min_count = int(file.get("min_markers", min(m.min_count, count)))
    fields: dict[str, Any] = {
        "hsv_ranges": ranges,
        "spine_end": spine,
        "expected_count": count,
        "min_count": min_count,
        "min_area_px": float(
            args.min_area if args.min_area is not None else file.get("min_area_px", m.min_area_px)
        ),
        "max_area_px": float(
            args.max_area if args.max_area is not None else file.get("max_area_px", m.max_area_px)
        ),
        "min_circularity": float(
            args.min_circularity
            if args.min_circularity is not None
            else file.get("min_circularity", m.min_circularity)
        ),
        "downscale": int(file.get("downscale", m.downscale)),
    }
    if not (1 <= min_count <= count):
        raise ConfigError(f"markers: need 1 <= min_markers <= markers, got {min_count} and {count}")
    roi_v = args.roi if args.roi is not None else file.get("roi")
    roi = None
    if roi_v is not None:
        try:
            parts = [int(float(v)) for v in (roi_v.split(",") if isinstance(roi_v, str) else roi_v)]
            x, y, w, h = parts
        except (ValueError, TypeError):
            raise ConfigError(f"roi {roi_v!r}: expected X,Y,WIDTH,HEIGHT in pixels") from None
        if w <= 0 or h <= 0 or x < 0 or y < 0:
            raise ConfigError(f"roi {roi_v!r}: width and height must be > 0, x and y >= 0")
        roi = (x, y, w, h)
    return VisionSettings(VisionConfig(markers=replace(m, **fields)), roi, camera)


def mask_outside(image: np.ndarray, roi: tuple[int, int, int, int] | None) -> np.ndarray:
    """The frame with every pixel outside ``roi`` black (coordinates unchanged, so X_c is too)."""
    if roi is None:
        return image
    x, y, w, h = roi
    out = np.zeros_like(image)
    out[y : y + h, x : x + w] = image[y : y + h, x : x + w]
    return out


class RoiShapeSensor(ShapeSensor):
    """:class:`~qpflip.vision.sensor.ShapeSensor` that ignores the pixels outside a rectangle."""

    def __init__(self, settings: VisionSettings) -> None:
        super().__init__(settings.vision)
        self.roi = settings.roi

    def __call__(self, image: np.ndarray, t: float) -> TimedShape:
        return super().__call__(mask_outside(image, self.roi), t)
