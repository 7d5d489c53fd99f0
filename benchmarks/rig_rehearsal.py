"""The rig rehearsal's long runs: books 1, 3, 5 at 125 Hz and book 1 at 500 Hz through the real
clients, the Table II targets, the links' latency, and faults mid-Rub and mid-Shape.

    python benchmarks/rig_rehearsal.py --out runs/rig_bench            # everything (~20 min)
    python benchmarks/rig_rehearsal.py --only runs --out runs/rig_bench
    python benchmarks/rig_rehearsal.py --only faults --out runs/rig_bench
    python benchmarks/rig_rehearsal.py --only latency

Each run's row also gives the image age (the stand-in's frame stamps matched with the run's
``run_frames.csv``, :mod:`qpflip.testing.image_age`) and the frame rate delivered.

Binds the fixed UR ports (29999, 30003, 30004) on 127.0.0.1: nothing else may hold them.
Writes ``results.md`` and ``results.json`` to ``--out`` and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from qpflip.app.episodes import REACH_LIMIT_S, THETA_TOLERANCE_DEG, X_C_TOLERANCE_PX, settle_index
from qpflip.config import load_robot_config
from qpflip.sim.books import get_book
from qpflip.testing.image_age import image_age, read_rows
from qpflip.testing.rig import FAULTS, SHAPE_TARGETS, RigConfig, RigStandIn
from qpflip.testing.rig_harness import CTRL_C, Rehearsal, joint_limit_violations, rehearse

LIM = load_robot_config().limits


def shape_verdict(r: Rehearsal) -> dict[str, object]:
    """Table II judgement from run.csv (the same rule as qpflip table2)."""
    target = SHAPE_TARGETS.get(r.config.book)
    if target is None or not r.rows:
        return {}
    t, theta, x_c = r.column("t"), r.column("theta"), r.column("x_c")
    in_shape = np.array([row["stage"] == "shape" for row in r.rows])
    if not in_shape.any():
        return {"reached_s": math.nan, "pass": False, "frames": 0}
    t0 = t[np.argmax(in_shape)]
    sel = in_shape & np.isfinite(theta)
    ts, e_th, e_x = t[sel] - t0, theta[sel] - target[0], x_c[sel] - target[1]
    if ts.size == 0:
        return {"reached_s": math.nan, "pass": False, "frames": 0}
    i = settle_index(e_th, e_x)
    reached = float(ts[i]) if i < len(ts) else math.nan
    last = ts >= ts[-1] - 1.0
    return {
        "frames": int(sel.sum()),
        "reached_s": reached,
        "final_e_theta": float(np.median(e_th[last])),
        "final_e_x_c": float(np.median(e_x[last])),
        "std_theta_last5s": float(np.std(theta[sel][ts >= ts[-1] - 5.0])),
        "in_tol_share": float(
            np.mean((np.abs(e_th) <= THETA_TOLERANCE_DEG) & (np.abs(e_x) <= X_C_TOLERANCE_PX))
        ),
        "pass": bool(math.isfinite(reached) and reached <= REACH_LIMIT_S and ts[-1] >= REACH_LIMIT_S),
    }


def row_of(r: Rehearsal) -> dict[str, object]:
    """One result row."""
    s = r.summary
    book = get_book(r.config.book)
    p1 = s.get("p_des_1")
    err = (p1 - book.table_i) / book.table_i if p1 is not None and math.isfinite(p1) else math.nan
    late = s.get("cycles_late", 0)
    return {
        "book": r.config.book,
        "hz": round(1 / r.config.period),
        "fault": r.fault,
        "fault_stage": r.fault_stage,
        "fault_t": r.fault_t,
        "rc": r.rc,
        "outcome": s.get("outcome"),
        "reason": s.get("reason"),
        "cycles": s.get("cycles"),
        "duration_s": s.get("duration_s"),
        "wall_s": round(r.wall, 1),
        "p_des_1": p1,
        "table_i": book.table_i,
        "p_des_1_error": err,
        "rub_trials": s.get("rub_trials"),
        "violations": joint_limit_violations(r, LIM.q_min, LIM.q_max),
        "cycles_late": late,
        "late_share": late / s["cycles"] if s.get("cycles") else math.nan,
        "cycle_gap_max_ms": 1e3 * s.get("cycle_gap_max_s", math.nan),
        "camera_frames": (s.get("camera") or {}).get("frames"),
        "final_qd_zero": r.final.get("qd") == [0.0] * 6 if r.final else None,
        "files": r.files,
        "shape": shape_verdict(r),
        "image_age": age_of(r),
    }


def age_of(r: Rehearsal) -> dict[str, object]:
    """The image age through the run (stand-in renderings matched with the run's frames)."""
    a = image_age(read_rows(r.out / "stand_in_frames.csv"), read_rows(r.out / "run_frames.csv"))
    return {
        "taken": a.taken,
        "fps": a.fps_arrived,
        "age_ms": [1e3 * a.age.median, 1e3 * a.age.p95, 1e3 * a.age.max],
        "render_ms": [1e3 * a.scene_to_encoded.median, 1e3 * a.scene_to_encoded.p95],
        "transport_ms": [1e3 * a.sent_to_arrival.median, 1e3 * a.sent_to_arrival.p95],
        "wait_ms": [1e3 * a.arrival_to_taken.median, 1e3 * a.arrival_to_taken.p95],
    }


def latency(period: float, steps: int = 5) -> dict[str, object]:
    """Cycles between a speedJ step and its first sign in the streamed joint velocity (the
    docs/hardware.md sec. 9 measurement), through URBackend against the stand-in."""
    from qpflip.backends.ur.backend import URBackend
    from qpflip.backends.ur.from_robot import ur_config_from_robot

    found = []
    with RigStandIn(RigConfig(book=1, period=period, lifetime=60)):
        config = ur_config_from_robot(load_robot_config(), "127.0.0.1")
        with URBackend(config) as backend:
            for trial in range(steps):
                qd, cmd = [], np.zeros(6)
                sign = 1.0 if trial % 2 == 0 else -1.0
                for k in range(40):
                    obs = backend.read()
                    qd.append(obs.qd[5])
                    cmd = np.zeros(6)
                    if k >= 10:
                        cmd[5] = sign * 0.05
                    backend.command(cmd)
                for _ in range(30):  # back to rest
                    backend.read()
                    backend.command(np.zeros(6))
                moved = np.flatnonzero(np.abs(np.asarray(qd)) > 0.0005)
                found.append(int(moved[0] - 10) if moved.size else -1)
            backend.stop()
    return {"period": period, "cycles": found, "max": max(found)}


def fmt(v: object, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else format(v, spec)
    return str(v)


def markdown(runs: list[dict], faults: list[dict], lat: list[dict]) -> str:
    out = []
    if runs:
        out += [
            "| book | Hz | outcome | rc | 1P_des (Table I) | error | trials | shape reached [s] | "
            "final E_Theta / E_X_c | Theta std last 5 s | violations | late cycles | worst gap [ms] | "
            "image age median / p95 / max [ms] | fps | wall [s] |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in runs:
            sh = r["shape"] or {}
            ag = r.get("image_age") or {}
            age = "/".join(f"{v:.0f}" for v in ag.get("age_ms", [])) or "-"
            out.append(
                f"| {r['book']} | {r['hz']} | {r['outcome']} | {r['rc']} | {fmt(r['p_des_1'], '.0f')} "
                f"({r['table_i']:.0f}) | {100 * r['p_des_1_error']:+.1f} % | {r['rub_trials']} | "
                f"{fmt(sh.get('reached_s'), '.1f') if sh else 'hold'} | "
                f"{fmt(sh.get('final_e_theta'), '+.1f')} / {fmt(sh.get('final_e_x_c'), '+.0f')} | "
                f"{fmt(sh.get('std_theta_last5s'), '.1f')} | {r['violations']} | "
                f"{r['cycles_late']} of {r['cycles']} | "
                f"{r['cycle_gap_max_ms']:.0f} | {age} | {fmt(ag.get('fps'), '.1f')} | {r['wall_s']} |"
            )
    if faults:
        out += [
            "",
            "| fault | injected in (t [s]) | outcome | reason | rc | arm at rest | violations | files |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in faults:
            files = (
                "all 4"
                if {"run.csv", "run_summary.json", "run_events.json", "run.png"} <= set(r["files"])
                else r["files"]
            )
            out.append(
                f"| {r['fault']} | {r['fault_stage']} ({fmt(r['fault_t'], '.1f')}) | {r['outcome']} | "
                f"{str(r['reason'])[:90]} | {r['rc']} | {r['final_qd_zero']} | {r['violations']} | {files} |"
            )
    if lat:
        out += ["", "| period [s] | cycles from speedJ step to measured qd (5 steps) |", "|---|---|"]
        out += [f"| {x['period']} | {x['cycles']} |" for x in lat]
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/rig_bench"))
    ap.add_argument("--only", choices=("runs", "faults", "latency"), default=None)
    ap.add_argument("--fault-book", type=int, default=1)
    ap.add_argument(
        "--books", default="1:0.008,3:0.008,5:0.008,1:0.002", help="BOOK:PERIOD,... of --only runs"
    )
    ap.add_argument(
        "--faults", default=None, help="STAGE:FAULT,... (default: every fault mid-Rub and mid-Shape)"
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    runs, faults, lat = [], [], []
    t0 = time.monotonic()
    if args.only in (None, "latency"):
        lat = [latency(0.008), latency(0.002)]
        print(markdown([], [], lat), flush=True)
    if args.only in (None, "runs"):
        for item in args.books.split(","):
            book, period = int(item.split(":")[0]), float(item.split(":")[1])
            r = rehearse(
                RigConfig(book=book, period=period),
                args.out / f"book{book}_{round(1 / period)}hz",
                duration=300.0,  # book 5 needs ~30 rub trials: 150 s ran out at P_des 7763
                timeout=420.0,
            )
            runs.append(row_of(r))
            print(markdown(runs[-1:], [], []), flush=True)
    if args.only in (None, "faults"):
        plan = [(st, f) for st in ("rub", "shape") for f in (*FAULTS, CTRL_C)]
        if args.faults:
            plan = [(x.split(":")[0], x.split(":")[1]) for x in args.faults.split(",")]
        for stage, fault in plan:
            after = 1.0 if stage == "rub" else 3.0
            r = rehearse(
                RigConfig(book=args.fault_book),
                args.out / f"fault_{fault}_{stage}",
                fault=fault,
                at_stage=stage,
                after=after,
                duration=150.0,
                timeout=300.0,
            )
            faults.append(row_of(r))
            print(markdown([], faults[-1:], []), flush=True)
    (args.out / "results.json").write_text(
        json.dumps({"runs": runs, "faults": faults, "latency": lat}, indent=1, default=str)
    )
    text = markdown(runs, faults, lat)
    (args.out / "results.md").write_text(text)
    print(text)
    print(f"total wall time {time.monotonic() - t0:.0f} s")


if __name__ == "__main__":
    main()
