"""Time one 640x480 synthetic-camera frame: the renderer before issue 15 vs the current one.

Run: ``python benchmarks/camera_frame.py [--frames 300] [--episode [--seeds 0,1]] [--no-frames] [--json]``.
Nothing is asserted.

Frames. Two sets of render inputs (page edge, finger silhouette, time), rendered by both:

- ``shape``: the inputs of every frame the simulator rendered in Shape Control of Table II row 1
  (book 1, ``shape_camera_config()``, the held arch with the finger in front), recorded from one
  closed-loop run with the current renderer (~10 s, not timed);
- ``arcs``: the wide default camera (``CameraConfig()``) with a 0.22 m edge sweeping through bent
  arcs and a finger in front of a third of them (as ``benchmarks/vision_frame.py``).

Each set is timed with the default imaging (noise sigma 2, blur 0.7 px, no flicker: what the
simulator uses) and with flickering light (``flicker_amplitude=0.2``: the float lighting path).
Per frame the reference (``benchmarks/camera_reference.py``: the code of commit c385c44), the
current ``SyntheticCamera.render`` with its marker discs in numpy (``compiled=False``: the
renderer of session 12) and the current one (discs compiled, ``qpflip.sim._render``, where it
was built) run in turn (the order reversed every other frame) on the same inputs, each with
its own seeded generator, ``perf_counter_ns`` (wall) and ``process_time_ns`` (CPU time of the
process, all threads: less sensitive to other jobs on a shared machine) around each call, the
garbage collector paused.
The one-time cost of the current renderer (building the process-wide noise pool) is measured
first and reported apart.

``--episode``: Shape Control's real-time factor with the camera on. Table II row 1 runs end to end
(tare, Press, Rub, Up, 20 s of Shape Control), once with the reference renderer patched in and
once with the current one, for each of ``--seeds``; from the controller's progress calls
(one per cycle) the wall time spent in the Shape Control stage is set against its simulated time.
Also given: the time inside ``render`` and the whole episode's wall time.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_reference import ReferenceCamera
from qpflip.sim import camera as camera_module
from qpflip.sim.camera import SyntheticCamera, bent_edge
from qpflip.sim.camera_config import CameraConfig, ImagingConfig, shape_camera_config

Inputs = list[tuple[np.ndarray, float, np.ndarray | None]]
IMAGING = {
    "default": ImagingConfig(),
    "flicker": ImagingConfig(flicker_amplitude=0.2, flicker_hz=1.0),
}


def arc_inputs(n: int) -> Inputs:
    """n bent-arc edges of the wide camera, a finger in front of every third one."""
    out: Inputs = []
    for i in range(n):
        phase = i / max(n - 1, 1)
        edge = bent_edge(0.22, 120.0 - 40.0 * phase, 60.0 + 120.0 * phase)
        finger = None
        if i % 3 == 0:
            y, z = edge[len(edge) // 2]
            finger = np.array(
                [[y - 0.01, z + 0.006], [y + 0.01, z + 0.006], [y + 0.01, 0.5], [y - 0.01, 0.5]]
            )
        out.append((edge, i / 30.0, finger))
    return out


def shape_inputs(n: int) -> Inputs:
    """The render inputs of up to n frames of Shape Control, Table II row 1 (closed loop)."""
    from qpflip.app.episodes import TABLE2_ROWS, run_shape_episode

    seen: Inputs = []
    original = SyntheticCamera.develop  # the simulator develops the frames it is asked for

    def recording(self, edge_yz, t, starts, finger_yz=None, imaging=None):
        seen.append((np.array(edge_yz), float(t), None if finger_yz is None else np.array(finger_yz)))
        return original(self, edge_yz, t, starts, finger_yz, imaging)

    SyntheticCamera.develop = recording  # type: ignore[method-assign]  # this script only
    try:
        run_shape_episode(TABLE2_ROWS[0])
    finally:
        SyntheticCamera.develop = original  # type: ignore[method-assign]
    return seen[-n:]


def stats(ms: np.ndarray) -> dict[str, float]:
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def time_pair(config: CameraConfig, inputs: Inputs, imaging: ImagingConfig) -> dict[str, dict[str, float]]:
    """Reference, numpy-disc and current render of the same inputs, in turn; per-frame times [ms]."""
    cam = SyntheticCamera(config, imaging)
    ref = ReferenceCamera(cam)
    numpy_discs = SyntheticCamera(config, imaging, compiled=False)
    renders: dict[str, Callable[..., np.ndarray]] = {
        "reference": ref.render,
        "numpy discs": numpy_discs.render,
        "current": cam.render,
    }
    rngs = {k: np.random.default_rng(1) for k in renders}
    times: dict[str, list[int]] = {k: [] for k in renders}
    cpu: dict[str, list[int]] = {k: [] for k in renders}
    for edge, t, finger in inputs[:10]:  # warm-up
        for k, render in renders.items():
            render(edge, t, rngs[k], finger)
    gc.disable()
    try:
        for i, (edge, t, finger) in enumerate(inputs):
            order = list(renders) if i % 2 == 0 else list(renders)[::-1]
            for k in order:
                c0, t0 = time.process_time_ns(), time.perf_counter_ns()
                renders[k](edge, t, rngs[k], finger)
                times[k].append(time.perf_counter_ns() - t0)
                cpu[k].append(time.process_time_ns() - c0)
    finally:
        gc.enable()
    out = {
        k: {**stats(np.array(v) * 1e-6), "cpu_median_ms": float(np.median(cpu[k])) * 1e-6}
        for k, v in times.items()
    }
    out["ratio"] = {
        "median": out["reference"]["median_ms"] / out["current"]["median_ms"],
        "numpy_discs": out["numpy discs"]["median_ms"] / out["current"]["median_ms"],
    }
    return out


def pool_cost() -> float:
    """Seconds to build the noise pools of the default imaging (once per process)."""
    t0 = time.perf_counter()
    camera_module._normal_pool()
    camera_module._rounded_pool(ImagingConfig().noise_sigma)
    return time.perf_counter() - t0


def episode_rtf(use_reference: bool, seed: int = 0) -> dict[str, float]:
    """Table II row 1 end to end; Shape Control's simulated / wall time, render time."""
    from qpflip.app.episodes import TABLE2_ROWS, run_shape_episode
    from qpflip.backends.sim import SimConfig

    walls: list[float] = []
    render_s = [0.0]
    original = SyntheticCamera.develop  # the simulator develops the frames the controller reads
    refs: dict[int, ReferenceCamera] = {}
    ref_rng = np.random.default_rng(1000 + seed)  # the reference draws its own normals per frame

    def timed(self, edge_yz, t, starts, finger_yz=None, imaging=None):
        t0 = time.perf_counter()
        try:
            if use_reference:
                ref = refs.setdefault(id(self), ReferenceCamera(self))
                return ref.render(edge_yz, t, ref_rng, finger_yz, imaging)
            return original(self, edge_yz, t, starts, finger_yz, imaging)
        finally:
            render_s[0] += time.perf_counter() - t0

    from qpflip.vision.sensor import ShapeSensor

    vision_s = [0.0]
    sensor_call = ShapeSensor.__call__

    def timed_sensor(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return sensor_call(self, *a, **k)
        finally:
            vision_s[0] += time.perf_counter() - t0

    SyntheticCamera.develop = timed  # type: ignore[method-assign]  # this script only
    ShapeSensor.__call__ = timed_sensor  # type: ignore[method-assign]
    t0 = time.perf_counter()
    try:
        ep = run_shape_episode(
            TABLE2_ROWS[0],
            sim_config=SimConfig(seed=seed),
            progress=lambda done, total: walls.append(time.perf_counter()),
        )
    finally:
        SyntheticCamera.develop = original  # type: ignore[method-assign]
        ShapeSensor.__call__ = sensor_call  # type: ignore[method-assign]
    wall = time.perf_counter() - t0
    log = ep.log
    cycles = int(ep.summary["cycles"])
    stage = np.array([str(s) for s in log.column("stage")[:cycles]])
    t = np.asarray(log.column("t")[:cycles], float)
    shape = np.flatnonzero(np.char.find(stage, "shape") >= 0)
    sim = t[shape[-1]] - t[shape[0]]
    shape_wall = walls[shape[-1]] - walls[shape[0]]
    sh = ep.summary["shape"]
    return {
        "seed": seed,
        "episode_wall_s": wall,
        "render_s": render_s[0],
        "vision_s": vision_s[0],
        "shape_sim_s": float(sim),
        "shape_wall_s": shape_wall,
        "shape_rtf": float(sim / shape_wall),
        "reached_s": sh["reached_s"],
        "final_theta": sh["final_theta"],
        "final_x_c": sh["final_x_c"],
        "p_des_1": ep.summary.get("p_des_1"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=300, help="frames per set (default 300)")
    parser.add_argument("--episode", action="store_true", help="also Shape Control's real-time factor")
    parser.add_argument("--seeds", default="0,1", help="episode seeds with --episode (default 0,1)")
    parser.add_argument("--no-frames", action="store_true", help="skip the frame timing")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    report: dict[str, object] = {"pool_build_s": pool_cost()}
    sets = {}
    if not args.no_frames:
        sets = {
            "shape": (shape_camera_config(), shape_inputs(args.frames)),
            "arcs": (CameraConfig(), arc_inputs(args.frames)),
        }
    frames: dict[str, object] = {}
    for name, (config, inputs) in sets.items():
        for label, imaging in IMAGING.items():
            frames[f"{name}/{label}"] = {"n": len(inputs), **time_pair(config, inputs, imaging)}
    report["frames"] = frames
    if args.episode:
        runs: dict[str, list[dict[str, float]]] = {"reference": [], "current": []}
        for seed in [int(x) for x in args.seeds.split(",") if x]:
            for k in ("reference", "current"):
                runs[k].append(episode_rtf(k == "reference", seed))
        report["episode"] = runs
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"noise pool build (once per process): {report['pool_build_s'] * 1e3:.0f} ms\n")
    print(
        "| frames | renderer | median ms | p99 ms | max ms | ref / current (medians) "
        "| numpy discs / current | CPU median ms |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, row in frames.items():
        assert isinstance(row, dict)
        for k in ("reference", "numpy discs", "current"):
            s = row[k]
            ratio = f"{row['ratio']['median']:.1f}x" if k == "current" else ""
            discs = f"{row['ratio']['numpy_discs']:.2f}x" if k == "current" else ""
            print(
                f"| {name} ({row['n']}) | {k} | {s['median_ms']:.2f} | {s['p99_ms']:.2f} | "
                f"{s['max_ms']:.2f} | {ratio} | {discs} | {s['cpu_median_ms']:.2f} |"
            )
    if args.episode:
        print(
            "\n| Table II row 1 | seed | episode wall s | in render s | in vision s | Shape Control sim s "
            "| wall s | RTF "
            "| reached s | final Theta | final X_c |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for k, rows in runs.items():
            for r in rows:
                print(
                    f"| {k} | {r['seed']} | {r['episode_wall_s']:.2f} | {r['render_s']:.2f} | "
                    f"{r['vision_s']:.2f} | "
                    f"{r['shape_sim_s']:.1f} | {r['shape_wall_s']:.2f} | {r['shape_rtf']:.1f}x | "
                    f"{r['reached_s']:.3f} | {r['final_theta']:.3f} | {r['final_x_c']:.2f} |"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
