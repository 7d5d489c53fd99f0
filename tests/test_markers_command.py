"""``qpflip markers`` on images qpflip did not render: drawn here with cv2 (other backgrounds,
marker shades and sizes, missing markers), and on a camera spec (a replayed folder)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from qpflip.app.cli import main
from qpflip.vision.shape_features import polygon_features


def _scene(
    background: str = "paper",
    colours: list[tuple[int, int, int]] | None = None,
    radius: int = 7,
    skip: tuple[int, ...] = (),
    w: int = 640,
    h: int = 480,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """A page edge bent as an arc from the spine (bottom left) with 7 round markers on it."""
    rng = np.random.default_rng(seed)
    if background == "paper":
        img = np.full((h, w, 3), (225, 230, 232), np.uint8)
    elif background == "dark":
        img = np.full((h, w, 3), (40, 35, 30), np.uint8)
    else:  # a noisy wood-ish gradient
        grad = np.linspace(60, 160, w, dtype=np.float32)[None, :, None]
        img = np.clip(grad * np.array([0.9, 0.75, 0.55], np.float32) + rng.normal(0, 6, (h, w, 3)), 0, 255)
        img = img.astype(np.uint8)
    cx, cy, r = 330.0, 420.0, 230.0
    ang = np.radians(np.linspace(180.0, 30.0, 200))
    edge = np.column_stack([cx + r * np.cos(ang), cy - r * np.sin(ang)])
    cv2.polylines(img, [np.round(edge).astype(np.int32)], False, (250, 250, 250), 2, cv2.LINE_AA)
    marks = np.radians(np.linspace(175.0, 40.0, 7))
    centres = np.column_stack([cx + r * np.cos(marks), cy - r * np.sin(marks)])
    colours = colours or [(30, 30, 200)] * 7
    for i, (x, y) in enumerate(centres):
        if i not in skip:
            cv2.circle(img, (round(x), round(y)), radius, colours[i], -1, cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    return img, centres


def _run(capsys, image, tmp_path, *extra):
    src = tmp_path / "page.png"
    cv2.imwrite(str(src), image)
    out = tmp_path / "overlay.png"
    rc = main(["markers", str(src), "--out", str(out), *extra])
    return rc, capsys.readouterr().out, out


@pytest.mark.parametrize("background", ["paper", "dark", "wood"])
def test_finds_all_markers_in_order_on_other_backgrounds(capsys, tmp_path, background):
    shades = [
        (30, 30, 200),
        (10, 10, 150),
        (60, 60, 240),
        (20, 40, 190),
        (50, 20, 220),
        (0, 0, 120),
        (40, 40, 255),
    ]
    image, centres = _scene(background, colours=shades, radius=6 + (background == "wood"))
    rc, out, overlay = _run(capsys, image, tmp_path, "--spine-end", "left")
    assert rc == 0, out
    assert "markers: 7 of 7 expected (ok)" in out
    assert "hint:" not in out
    found = [
        tuple(map(float, (line.split("x=")[1].split()[0], line.split("y=")[1].split()[0])))
        for line in out.splitlines()
        if line.strip().startswith(tuple(f"{i}:" for i in range(7)))
    ]
    assert np.max(np.abs(np.array(found) - centres)) < 1.0  # in order from the spine, sub-pixel
    theta = float(out.split("Theta = ")[1].split()[0])
    assert 180 < theta < 330
    written = cv2.imread(str(overlay))
    assert written is not None and written.shape == image.shape


def test_sizes_from_small_to_large_markers(capsys, tmp_path):
    for radius in (4, 12):
        image, _ = _scene(radius=radius)
        rc, out, _ = _run(capsys, image, tmp_path)
        assert rc == 0 and "7 of 7" in out, (radius, out)


def test_one_missing_marker_still_gives_a_shape(capsys, tmp_path):
    image, _ = _scene(skip=(3,))
    rc, out, _ = _run(capsys, image, tmp_path)
    assert rc == 0 and "markers: 6 of 7 expected (ok)" in out
    assert "hint:" in out  # says a marker is missing


def test_three_missing_markers_no_shape_and_a_hint(capsys, tmp_path):
    image, _ = _scene(skip=(1, 3, 5))
    rc, out, _ = _run(capsys, image, tmp_path)
    assert rc == 1
    assert "too few markers" in out and "shape: none" in out
    assert "hint: only 4 of 7" in out


def test_wrong_colour_hint_names_the_hue(capsys, tmp_path):
    image, _ = _scene(colours=[(200, 60, 20)] * 7)  # blue markers, red range
    rc, out, _ = _run(capsys, image, tmp_path)
    assert rc == 1 and "hint: colour" in out and "--hsv" in out
    hue = int(out.split("hue ~")[1].split(":")[0])
    assert 100 <= hue <= 125
    rc, out, _ = _run(capsys, image, tmp_path, "--hsv", f"{hue - 10},90,40:{hue + 10},255,255")
    assert rc == 0 and "7 of 7" in out


def test_background_in_the_colour_range_is_named(capsys, tmp_path):
    image, _ = _scene(skip=(2, 4))
    rng = np.random.default_rng(1)
    for y, x in zip(rng.integers(0, 478, 800), rng.integers(0, 638, 800)):
        image[y : y + 3, x : x + 3] = (20, 20, 160)  # red speckle all over (a reddish, noisy background)
    rc, out, _ = _run(capsys, image, tmp_path)
    assert "markers: 5 of 7" in out
    assert "small blobs" in out and "background" in out


def test_small_markers_hint_the_size_limit(capsys, tmp_path):
    image, _ = _scene(radius=2)
    rc, out, _ = _run(capsys, image, tmp_path)
    assert rc == 1 and "hint: size" in out and "--min-area" in out


def test_squares_hint_the_circularity(capsys, tmp_path):
    image, centres = _scene(skip=tuple(range(7)))
    for x, y in centres:
        pts = np.array([[x - 9, y - 2], [x + 9, y - 2], [x + 9, y + 2], [x - 9, y + 2]], np.int32)
        cv2.fillPoly(image, [pts], (30, 30, 200))
    rc, out, _ = _run(capsys, image, tmp_path)
    assert rc == 1 and "hint: circularity" in out


def test_roi_ignores_a_red_blob_outside(capsys, tmp_path):
    image, _ = _scene()
    cv2.circle(image, (600, 40), 8, (30, 30, 200), -1)  # an eighth red dot, far from the page
    rc, out, _ = _run(capsys, image, tmp_path)
    assert rc == 1 and "too many markers" in out
    rc, out, _ = _run(capsys, image, tmp_path, "--roi", "0,100,640,380")
    assert rc == 0 and "7 of 7" in out


def test_camera_spec_source_and_vision_file(capsys, tmp_path):
    image, _ = _scene("dark")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0001.png"), image)
    cfg = tmp_path / "vision.toml"
    cfg.write_text('[vision]\nspine_end = "left"\nmarkers = 7\nmin_area_px = 15\n')
    out_png = tmp_path / "cam.png"
    rc = main(["markers", f"folder:{frames}@10", "--vision-config", str(cfg), "--out", str(out_png)])
    out = capsys.readouterr().out
    assert rc == 0 and "camera folder:" in out and "7 of 7" in out
    assert out_png.exists()


def test_bad_options_are_usage_errors(capsys, tmp_path):
    image, _ = _scene()
    src = tmp_path / "p.png"
    cv2.imwrite(str(src), image)
    assert main(["markers", str(src), "--hsv", "0,90:10,255,255"]) == 2
    assert "H,S,V:H,S,V" in capsys.readouterr().err
    assert main(["markers", str(tmp_path / "missing.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_theta_of_the_drawn_arc_matches_its_polygon(capsys, tmp_path):
    image, centres = _scene()
    rc, out, _ = _run(capsys, image, tmp_path)
    theta = float(out.split("Theta = ")[1].split()[0])
    # A cubic through an arc of 135 deg: its polygon is not the markers' one, but both bend the same way.
    assert math.isfinite(theta) and theta < polygon_features(centres[[0, 2, 4, 6]])[0] + 60
