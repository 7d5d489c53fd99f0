"""Replay the rig's delays in the simulator, each alone and all together (docs/hardware.md, "Rig
delays replayed in the simulator").

Runs in simulated time (``qpflip.testing.sim_delays.DelayedBackend``), so the figures do not depend
on the host's load; the same command gives the same table. Books 1 and 3 run as the Table II
Shape Control episodes (``qpflip table2``), book 5 as the plain episode (``qpflip sim``).

    PYTHONPATH=src python benchmarks/rig_delays.py [--books 1,3,5] [--delays none,cmd,...]
        [--jobs 2] [--latency-cycles N] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from qpflip.app.episodes import TABLE2_ROWS, SimEpisode, run_shape_episode, run_sim_episode
from qpflip.backends.sim import SimBackend
from qpflip.control.controller import ControllerConfig
from qpflip.control.stage_config import StageConfig
from qpflip.testing.sim_delays import RIG_DELAYS, DelayConfig, DelayedBackend, tactile_latency_of

NONE = DelayConfig()
DELAYS: dict[str, DelayConfig] = {
    "none": NONE,
    "cmd": replace(NONE, command_cycles=RIG_DELAYS.command_cycles),
    "accel": replace(NONE, acceleration=RIG_DELAYS.acceleration),
    "late": replace(NONE, late_fraction=RIG_DELAYS.late_fraction),
    "tactile": replace(
        NONE,
        tactile_rate=RIG_DELAYS.tactile_rate,
        tactile_phase=RIG_DELAYS.tactile_phase,
        tactile_transport=RIG_DELAYS.tactile_transport,
    ),
    "tactile_hold": replace(
        NONE, tactile_rate=RIG_DELAYS.tactile_rate, tactile_phase=RIG_DELAYS.tactile_phase
    ),
    "tactile_transport": replace(NONE, tactile_rate=125.0, tactile_transport=RIG_DELAYS.tactile_transport),
    "camera": replace(NONE, camera_latency=RIG_DELAYS.camera_latency, camera_stamp="arrival"),
    "camera_capture": replace(NONE, camera_latency=RIG_DELAYS.camera_latency, camera_stamp="capture"),
    "all": RIG_DELAYS,
    "all_capture": replace(RIG_DELAYS, camera_stamp="capture"),
}


def first_press(ep: SimEpisode) -> dict[str, Any]:
    """Settle time of the first Press (episode start to its first exit) and P_s's peak-to-peak
    over the last 0.3 s (the settle time) before that exit (or the end of the press)."""
    log = ep.log
    t, stage, p_s = log.column("t"), log.column("stage"), log.column("p_s")
    in_press = np.array([s == "press" for s in stage])
    t0 = t[np.argmax(in_press)] if in_press.any() else math.nan
    exits = [e for e in log.events if e["from"] == "press" and e["to"] != "press"]
    t_end = exits[0]["t"] if exits else (t[in_press][-1] if in_press.any() else math.nan)
    settled = bool(exits) and exits[0]["to"] == "rub"
    window = in_press & (t >= t_end - 0.3) & (t <= t_end) & np.isfinite(p_s)
    p2p = float(np.ptp(p_s[window])) if window.any() else math.nan
    return {"press_settle_s": (t_end - t0) if settled else math.nan, "press_p2p": p2p}


def shape_stats(ep: SimEpisode) -> dict[str, Any]:
    """Shape Control errors at the end and the std of Theta and X_c over its last 5 s."""
    s = ep.summary.get("shape")
    if not s:
        return {}
    from qpflip.app.episodes import shape_series

    t, theta, x_c = shape_series(ep.log)
    last = t >= (t[-1] - 5.0) if t.size else np.zeros(0, bool)
    return {
        "shape_pass": s["pass"],
        "reached_s": s["reached_s"],
        "final_e_theta": s["final_e_theta"],
        "final_e_x_c": s["final_e_x_c"],
        "theta_std5": float(np.std(theta[last])) if last.any() else math.nan,
        "x_c_std5": float(np.std(x_c[last])) if last.any() else math.nan,
        "theta_mean_err5": float(np.mean(theta[last]) - s["theta_des"]) if last.any() else math.nan,
    }


def run_one(job: tuple[int, str, int, float | None, float, float, float]) -> dict[str, Any]:
    """One book under one delay set (camera latency overridden when given, loop gains scaled)."""
    book, name, latency_cycles, camera_latency, press_scale, tilt_scale, tactile_latency = job
    delays = DELAYS[name]
    if camera_latency is not None and delays.camera_latency:
        delays = replace(delays, camera_latency=camera_latency)
    sc = StageConfig()
    if press_scale != 1.0 or tilt_scale != 1.0:
        pg, tg = sc.press_gains, sc.tilt_gains
        sc = replace(
            sc,
            press_gains=replace(pg, kp=pg.kp * press_scale, ki=pg.ki * press_scale),
            tilt_gains=replace(tg, kp=tg.kp * tilt_scale),
        )

    def wrap(sim: SimBackend) -> DelayedBackend:
        return DelayedBackend(sim, delays)

    if tactile_latency < 0:  # "auto": declare the delays this row has
        tactile_latency = tactile_latency_of(delays, 0.008)
    cc = ControllerConfig(latency_cycles=latency_cycles, tactile_latency=tactile_latency)
    rows = {r.book: r for r in TABLE2_ROWS}
    if book in rows:
        ep = run_shape_episode(rows[book], stage_config=sc, controller_config=cc, wrap_backend=wrap)
    else:
        ep = run_sim_episode(book, stage_config=sc, controller_config=cc, wrap_backend=wrap)
    s = ep.summary
    out = {
        "book": book,
        "delays": name,
        "tactile_latency": tactile_latency,
        "outcome": s["outcome"],
        "reason": s["reason"],
        "p_des_1": s.get("p_des_1", math.nan),
        "p_des_1_error": s["p_des_1_error"],
        "rub_trials": s.get("rub_trials"),
        **first_press(ep),
        **shape_stats(ep),
    }
    return out


def fmt(v: Any, spec: str = ".1f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else format(v, spec)
    return str(v)


def table(rows: list[dict[str, Any]]) -> str:
    """The replay table (markdown)."""
    head = (
        "| book | delays | P_s prediction [ms] | outcome | 1P_des (err) | trials | press settle [s] "
        "| P_s p-p last 0.3 s | Table II | E_Theta end [deg] | E_X_c end [px] | Theta std 5 s | X_c std 5 s |"
    )
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        err = r["p_des_1_error"]
        p1 = f"{fmt(r['p_des_1'], '.0f')} ({fmt(100 * err, '+.1f')} %)" if math.isfinite(err) else "-"
        reached = r.get("reached_s")
        t2 = "-" if "shape_pass" not in r else (f"{reached:.1f} s" if r["shape_pass"] else "no")
        lines.append(
            f"| {r['book']} | {r['delays']} | {fmt(1000 * r['tactile_latency'], '.0f')} "
            f"| {r['outcome']} | {p1} | {fmt(r['rub_trials'])} "
            f"| {fmt(r['press_settle_s'], '.2f')} | {fmt(r['press_p2p'], '.0f')} | {t2} "
            f"| {fmt(r.get('final_e_theta'), '+.1f')} | {fmt(r.get('final_e_x_c'), '+.1f')} "
            f"| {fmt(r.get('theta_std5'), '.2f')} | {fmt(r.get('x_c_std5'), '.1f')} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--books", default="1,3,5")
    ap.add_argument("--delays", default=",".join(DELAYS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--latency-cycles", type=int, default=2, help="the controller's (qpflip run's default)")
    ap.add_argument("--camera-latency", type=float, default=None, help="[s], overrides the delay sets'")
    ap.add_argument("--press-scale", type=float, default=1.0, help="press kp and ki scaled by this")
    ap.add_argument("--tilt-scale", type=float, default=1.0, help="tilt kp scaled by this")
    ap.add_argument(
        "--tactile-latency",
        type=float,
        default=0.0,
        help="[s] the controller's P_s prediction (0: off; -1: each row's own delays)",
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    jobs = [
        (
            int(b),
            d,
            args.latency_cycles,
            args.camera_latency,
            args.press_scale,
            args.tilt_scale,
            args.tactile_latency,
        )
        for b in args.books.split(",")
        for d in args.delays.split(",")
    ]
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for r in pool.map(run_one, jobs):
            rows.append(r)
            print(table([r]).splitlines()[-1], file=sys.stderr, flush=True)  # progress
    print(table(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
