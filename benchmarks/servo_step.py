"""Servo step timing: QPServo per solver vs the raw solver call (floor) and Pink (peer).

Run: ``python benchmarks/servo_step.py [--steps 10000] [--period 0.008] [--out FILE.md]``
(``qpflip bench`` runs this file). Nothing is asserted: these machines are shared and noisy.

Method. A realistic finger trajectory (press, rub, up, shape references, see
:func:`page_flip_references`) is first run in closed loop with the default solver, recording
every cycle's inputs ``(q, qd_prev, refs)``. Each solver then replays exactly those inputs, so
all of them solve the same QPs. Timed per cycle with ``perf_counter_ns`` and the garbage
collector paused during each timed loop. Every variant of a table runs *interleaved* with the
others in blocks of 250 cycles on the same inputs, so their medians compare within one run:

- *step*: ``QPServo.step`` (input checks, kinematics, limit box, QP build, solve, projection,
  the :class:`ServoDiagnostics` record). Its ``residual`` and ``binding`` are computed on request
  (lazily, from what the record keeps); *step + full diagnostics* also reads both every cycle;
- *before*: the same step of the servo at git ``BASE_REF`` (the commit before issue 15's
  speed work), imported from the repository's history into a private package (if git is there);
- *pure-Python path*: the current step with ``compiled=False``, i.e. without the compiled kernel
  (``qpflip.servo._kernel``), which gives the same commands bit for bit;
- *solve*: the solver call inside the step (update + solve of the persistent workspace);
- *binding*: the current step with daqp called through its Python binding (``daqp.Model``,
  ``DaqpSolver(direct=False)``) instead of its C functions directly (``qpflip.servo._daqp``);
- *floor*: a bare, stateless ``daqp.solve`` on the same (H, f, lb, ub), outside qpflip (the
  issue's floor: the cheapest call daqp's Python interface offers);
- *daqp's C calls alone*: ``_daqp.Workspace.solve`` on the same QPs in turn (update + solve,
  warm-started), the solver's own work with one Python call around it;
- *pink*: ``pink.solve_ik`` on the equivalent weighted frame task (target = pose * exp(xi* dt),
  so its velocity is xi*) with ConfigurationLimit, VelocityLimit and AccelerationLimit set to the
  same caps, plus the ``Configuration.update`` (kinematics) it needs, per cycle.

Cartesian half-spaces (issue 13). The per-solver rows above use the joint limits alone. A second
table times, per solver, interleaved: the servo from before issue 13 (git ``PRE_CHANGE_REF``),
the servo at ``BASE_REF`` with 0 and 6 half-spaces, and the current servo with 0, 2, 6 and 10 of
the robot file's half-spaces (the table plane under the listed points; see :data:`HALF_SPACES`).
``rows active`` counts the cycles that solved the QP with rows instead of the box QP,
``evaluated`` those that evaluated the rows exactly (the others passed the activation test).
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

from qpflip.app.timing import TimingStats, markdown_table
from qpflip.config import NQ, RobotConfig, load_robot_config
from qpflip.servo.qp import KERNEL_AVAILABLE, QPServo
from qpflip.servo.solvers import NATIVE_SOLVERS, DaqpSolver, daqp_direct_library
from qpflip.servo.tasks import TaskReferences


def page_flip_references(steps: int, period: float, seed: int = 0) -> list[TaskReferences]:
    """References shaped like a page flip: press, rub, up, shape control, with sensor-like noise."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(steps):
        s = k / steps
        t = k * period
        noise = rng.normal(0.0, 1.0, 3)
        if s < 0.2:  # press: normal approach, decaying
            v_t, v_v, w = 0.0, 0.01 * np.exp(-t / 2.0), 0.0
        elif s < 0.6:  # rub: constant tangential velocity, finger tilting as the page buckles
            v_t, v_v, w = 0.006, 0.0, 0.05 * np.sin(0.5 * t)
        elif s < 0.8:  # up: lighter press, moving on
            v_t, v_v, w = 0.006, -0.003, 0.08 * np.sin(0.7 * t)
        else:  # shape control: slow tangential corrections
            v_t, v_v, w = 0.003 * np.sin(0.3 * t), 0.001 * np.sin(t), 0.02 * np.sin(0.4 * t)
        out.append(TaskReferences(v_t + 2e-4 * noise[0], v_v + 2e-4 * noise[1], w + 5e-3 * noise[2]))
    return out


def record_trajectory(config: RobotConfig, refs: list[TaskReferences]):
    """Closed-loop run with the default solver: per-cycle inputs (q, qd_prev, refs)."""
    servo = QPServo(config)
    q, qd = config.q_nominal.copy(), np.zeros(6)
    inputs = []
    for r in refs:
        inputs.append((q.copy(), qd.copy(), r))
        qd, _ = servo.step(q, qd, r)
        q = q + qd * config.period
    return inputs


BASE_REF = "c385c44"
"""The commit before issue 15's speed work (the "before" of the first table)."""


def time_servo(config: RobotConfig, solver: str, inputs, block: int = 250) -> dict[str, np.ndarray]:
    """Per-cycle durations [s], interleaved in blocks on the same inputs: the step of the servo at
    ``BASE_REF`` (if git has it), the current step, the current step with its diagnostics' lazy
    fields read, and the solver call inside the current step; plus the QPs it solved (``"qps"``)."""
    variants: list[tuple[str, object, bool]] = []
    old = load_servo_at(BASE_REF, "qpflip_base")
    if old is not None:
        variants.append(("before", old(config, solver=solver), False))
    if KERNEL_AVAILABLE:
        variants.append(("python", QPServo(config, solver=solver, compiled=False), False))
    if solver == "daqp" and daqp_direct_library() is not None:  # daqp through its Python binding
        binding = QPServo(config, solver=solver)
        binding.solver = DaqpSolver(NQ, direct=False)
        variants.append(("binding", binding, False))
    variants.append(("step", QPServo(config, solver=solver), False))
    variants.append(("full", QPServo(config, solver=solver), True))
    n = len(inputs)
    times = {label: np.empty(n) for label, _, _ in variants}
    solve_t = np.empty(n)
    current = variants[-2][1]
    qps = []
    gc.collect()
    gc.disable()
    try:
        for start in range(0, n, block):
            for label, servo, full in variants:
                out = times[label]
                for i in range(start, min(start + block, n)):
                    q, qd_prev, r = inputs[i]
                    t0 = time.perf_counter_ns()
                    _, diag = servo.step(q, qd_prev, r)  # type: ignore[attr-defined]
                    if full:
                        _ = (diag.residual, diag.binding)  # computed on request: time it
                    out[i] = (time.perf_counter_ns() - t0) * 1e-9
                    if servo is current:
                        solve_t[i] = diag.solve_time
                        if solver == "daqp":
                            qps.append(
                                (servo._H.copy(), servo._f.copy(), servo.box.lb.copy(), servo.box.ub.copy())
                            )
    finally:
        gc.enable()
    times["solve"] = solve_t
    times["qps"] = qps  # type: ignore[assignment]
    return times


def time_floor(qps) -> np.ndarray:
    """Bare stateless ``daqp.solve`` on each recorded QP [s]."""
    import daqp

    A = np.zeros((0, 6))
    out = np.empty(len(qps))
    gc.collect()
    gc.disable()
    try:
        for i, (H, f, lb, ub) in enumerate(qps):
            t0 = time.perf_counter_ns()
            daqp.solve(H, f, A, ub, lb)
            out[i] = (time.perf_counter_ns() - t0) * 1e-9
    finally:
        gc.enable()
    return out


def time_direct(qps) -> np.ndarray | None:
    """daqp's own C calls on each recorded QP in turn, on one persistent workspace, as the servo
    makes them (``qpflip.servo._daqp``: update, then solve, warm-started) [s]; None where that
    path is not available."""
    library = daqp_direct_library()
    if library is None:
        return None
    from qpflip.servo import _daqp

    H, f, lb, ub = (a.copy() for a in qps[0])
    ws = _daqp.Workspace(library, H, f, np.zeros((0, H.shape[0])), ub, lb, np.zeros(len(f)), np.zeros(len(f)))
    out = np.empty(len(qps))
    gc.collect()
    gc.disable()
    try:
        for i, qp in enumerate(qps):
            for buffer, value in zip((H, f, lb, ub), qp):
                buffer[...] = value  # (outside the timed call: the servo builds them in place)
            t0 = time.perf_counter_ns()
            ws.solve(H, f, None, ub, lb)
            out[i] = (time.perf_counter_ns() - t0) * 1e-9
    finally:
        gc.enable()
    return out


def time_pink(config: RobotConfig, inputs) -> np.ndarray | None:
    """Pink's per-cycle cost on the equivalent task and limits [s], or None if pink is missing."""
    try:
        import pink
        import pinocchio as pin
        from pink.limits import AccelerationLimit, ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask
    except ImportError:
        return None
    from qpflip.servo.robot import FingerRobot

    robot = FingerRobot(config)
    model = robot.model
    lim = config.limits
    model.lowerPositionLimit = lim.q_min + lim.position_margin
    model.upperPositionLimit = lim.q_max - lim.position_margin
    model.velocityLimit = np.asarray(lim.velocity_max, dtype=float)
    w = np.asarray(config.servo.task_weights)
    task = FrameTask(
        config.finger.frame, position_cost=np.sqrt(w[:3]).tolist(), orientation_cost=np.sqrt(w[3:]).tolist()
    )
    accel = AccelerationLimit(model, np.asarray(lim.acceleration_max, dtype=float))
    limits = [ConfigurationLimit(model), VelocityLimit(model), accel]
    dt = config.period
    configuration = pink.Configuration(model, robot.data, inputs[0][0].copy())
    out = np.empty(len(inputs))
    gc.collect()
    gc.disable()
    try:
        for i, (q, qd_prev, r) in enumerate(inputs):
            t0 = time.perf_counter_ns()
            configuration.update(q)
            pose = configuration.get_transform_frame_to_world(config.finger.frame)
            task.set_target(pose * pin.exp6(pin.Motion(r.twist() * dt)))
            accel.set_last_integration(qd_prev, dt)
            pink.solve_ik(
                configuration,
                [task],
                dt,
                solver="daqp",
                damping=config.servo.damping,
                limits=limits,
                safety_break=False,
            )
            out[i] = (time.perf_counter_ns() - t0) * 1e-9
    finally:
        gc.enable()
    return out


PRE_CHANGE_REF = "fdadbb2"
"""The commit before issue 13 (tasks/constraints as classes, Cartesian rows)."""

HALF_SPACES = {
    2: ("table@finger", "table@tool0"),
    6: (
        "table@finger",
        "table@pad_corner_0",
        "table@pad_corner_3",
        "table@tool0",
        "table@wrist_3_joint",
        "table@elbow_joint",
    ),
}
"""Half-spaces of the robot file per row. Not ``book_depth``: this trajectory is recorded without
it and presses the pad ~20 mm down, through that plane (the simulated episodes press <= 2 mm)."""


def load_servo_at(ref: str, package: str):
    """The ``QPServo`` class of the servo at git ``ref``, imported from the repository's history
    as the private package ``package`` (its ``qpflip.servo`` modules; the rest of qpflip is the
    current one), or None if git or the commit is not there."""
    import importlib
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parent.parent
    if package in sys.modules:
        return importlib.import_module(f"{package}.qp").QPServo
    folder = Path(tempfile.mkdtemp(prefix=f"{package}_")) / package
    folder.mkdir()
    try:
        names = subprocess.run(
            ["git", "-C", str(root), "ls-tree", "--name-only", ref, "src/qpflip/servo/"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.split()
        for path in names:
            if not path.endswith(".py"):
                continue
            text = subprocess.run(
                ["git", "-C", str(root), "show", f"{ref}:{path}"], check=True, capture_output=True, text=True
            ).stdout
            (folder / Path(path).name).write_text(text.replace("qpflip.servo.", f"{package}."))
    except (OSError, subprocess.CalledProcessError):
        return None
    sys.path.insert(0, str(folder.parent))
    return importlib.import_module(f"{package}.qp").QPServo


def load_pre_change(ref: str = PRE_CHANGE_REF):
    """The ``QPServo`` class of the servo before issue 13 (git ``ref``), or None (no git)."""
    return load_servo_at(ref, "qpflip_pre13")


def time_interleaved(
    config: RobotConfig, solver: str, inputs, block: int = 250
) -> list[tuple[str, np.ndarray, int, int]]:
    """Whole-step durations [s] of the pre-issue-13 servo, of the ``BASE_REF`` servo with 0 and 6
    half-spaces and of the current one with 0/2/6/10, interleaved in blocks on the same inputs;
    with the counts of cycles that solved the QP with rows and that evaluated the rows exactly."""
    from qpflip.servo.robot import FingerRobot

    robot = FingerRobot(config)  # has a frame for every default constraint
    table = tuple(c for c in config.constraints if c.name.startswith("table@"))
    chosen = {k: tuple(c for c in config.constraints if c.name in names) for k, names in HALF_SPACES.items()}
    variants: list[tuple[str, object]] = []
    old = load_pre_change()
    if old is not None:
        variants.append(
            (
                f"before issue 13 ({PRE_CHANGE_REF}), joint limits",
                old(config.with_constraints(()), solver=solver),
            )
        )
    base = load_servo_at(BASE_REF, "qpflip_base")
    if base is not None:
        for k in (0, 6):
            variants.append(
                (
                    f"before issue 15 ({BASE_REF}), {k} half-spaces",
                    base(config.with_constraints(chosen.get(k, ())), robot=robot.clone(), solver=solver),
                )
            )
    variants.append(
        ("0 half-spaces", QPServo(config.with_constraints(()), robot=robot.clone(), solver=solver))
    )
    for k in HALF_SPACES:
        variants.append(
            (
                f"{k} half-spaces",
                QPServo(config.with_constraints(chosen[k]), robot=robot.clone(), solver=solver),
            )
        )
    variants.append(
        (
            f"{len(table)} half-spaces (the table planes)",
            QPServo(config.with_constraints(table), robot=robot.clone(), solver=solver),
        )
    )
    unchecked = QPServo(config.with_constraints(table), robot=robot.clone(), solver=solver)
    unchecked.stopping = None  # the rows alone: what the stopping check costs (docs/servo.md)
    variants.append((f"{len(table)} half-spaces, without the stopping check", unchecked))
    if KERNEL_AVAILABLE:
        variants.append(
            (
                f"{len(table)} half-spaces, pure-Python path (compiled=False)",
                QPServo(config.with_constraints(table), robot=robot.clone(), solver=solver, compiled=False),
            )
        )
    times = {label: np.empty(len(inputs)) for label, _ in variants}
    active = dict.fromkeys(times, 0)
    gc.collect()
    gc.disable()
    try:
        for start in range(0, len(inputs), block):
            for label, servo in variants:
                out = times[label]
                stack = getattr(servo, "constraints", None)
                for i in range(start, min(start + block, len(inputs))):
                    q, qd_prev, r = inputs[i]
                    t0 = time.perf_counter_ns()
                    servo.step(q, qd_prev, r)  # type: ignore[attr-defined]
                    out[i] = (time.perf_counter_ns() - t0) * 1e-9
                    if stack is not None and stack.any_active:
                        active[label] += 1
    finally:
        gc.enable()
    out = []
    for label, servo in variants:
        stack = getattr(servo, "constraints", None)
        evaluated = getattr(stack, "evaluations", -1) if stack is not None else 0
        out.append((label, times[label], active[label], evaluated))
    return out


def run(
    steps: int = 10_000,
    period: float = 0.008,
    solvers: tuple[str, ...] = NATIVE_SOLVERS,
    robot_file: str | Path | None = None,
) -> str:
    """Run the benchmark and return its report as Markdown (robot: ``robot_file`` or the packaged one)."""
    full = load_robot_config(robot_file).with_period(period)
    config = full.with_constraints(())  # the per-solver table: joint limits only
    inputs = record_trajectory(config, page_flip_references(steps, period))
    rows, medians = [], {}
    header = ["what", "median us", "p95 us", "p99 us", "max us", "> 2 ms", "> 8 ms"]
    daqp_qps = None
    ratios, kernel_ratios = [], []
    binding_ratio = None
    for name in solvers:
        print(f"timing {name} (before / step / step + full diagnostics, interleaved) ...", file=sys.stderr)
        series = time_servo(config, name, inputs)
        if name == "daqp":
            daqp_qps = series["qps"]
        labels = (
            ("before", f"{name}: whole step, before ({BASE_REF})"),
            ("python", f"{name}: whole step, pure-Python path (compiled=False)"),
            ("binding", f"{name}: whole step, daqp through its binding (DaqpSolver(direct=False))"),
            ("step", f"{name}: whole step (lazy diagnostics)"),
            ("full", f"{name}: whole step + full diagnostics (residual, binding)"),
            ("solve", f"{name}: solve only"),
        )
        for key, label in labels:
            if key in series:
                stats = TimingStats.from_seconds(series[key])
                medians[label] = stats.median_us
                rows.append([label] + stats.row())
        if "before" in series:
            ratios.append((name, float(np.median(series["step"]) / np.median(series["before"]))))
        if "python" in series:
            kernel_ratios.append((name, float(np.median(series["step"]) / np.median(series["python"]))))
        if "binding" in series:
            binding_ratio = float(np.median(series["step"]) / np.median(series["binding"]))
    if daqp_qps is not None:
        stats = TimingStats.from_seconds(time_floor(daqp_qps))
        medians["floor"] = stats.median_us
        rows.append(["floor: bare daqp.solve, same QPs"] + stats.row())
        direct = time_direct(daqp_qps)
        if direct is not None:
            stats = TimingStats.from_seconds(direct)
            medians["direct"] = stats.median_us
            rows.append(["daqp's C calls alone (update + solve, one workspace), same QPs"] + stats.row())
    print("timing pink ...", file=sys.stderr)
    pink_t = time_pink(config, inputs)
    if pink_t is not None:
        stats = TimingStats.from_seconds(pink_t)
        medians["pink"] = stats.median_us
        rows.append(["peer: pink.solve_ik + Configuration.update"] + stats.row())
    lines = [
        f"Servo step, {steps} cycles, period {period * 1e3:g} ms, UR5 + finger, {len(inputs)} QPs per solver "
        "(whole step: ServoDiagnostics with residual/binding computed on request; "
        "'+ full diagnostics' reads both every cycle; compiled kernel: "
        + ("built" if KERNEL_AVAILABLE else "NOT built, every step is the pure-Python path")
        + ")",
        "",
        markdown_table(header, rows),
        "",
    ]
    header2 = [
        "solver: whole step",
        "median us",
        "p95 us",
        "p99 us",
        "max us",
        "rows active",
        "evaluated",
        "median vs 0",
    ]
    rows2 = []
    for name in solvers:
        print(f"timing {name}, half-spaces, interleaved ...", file=sys.stderr)
        series2 = time_interleaved(full, name, inputs)
        zero = next(float(np.median(t)) for label, t, _, _ in series2 if label == "0 half-spaces")
        for label, t, n_active, evaluated in series2:
            stats = TimingStats.from_seconds(t)
            delta = stats.median_us - zero * 1e6
            rows2.append(
                [f"{name}: {label}"]
                + stats.row()[:4]
                + [str(n_active), str(evaluated) if evaluated >= 0 else "-"]
                + [f"{stats.median_us / (zero * 1e6):.3f}x ({delta:+.1f} us)"]
            )
    lines += [
        f"Half-spaces, interleaved in blocks of 250 cycles on the same {len(inputs)} inputs:",
        "",
        markdown_table(header2, rows2),
        "",
    ]
    step = medians.get("daqp: whole step (lazy diagnostics)")
    for name, ratio in ratios:
        lines.append(f"- {name} whole step / before ({BASE_REF}), medians, same run: {ratio:.3f}x")
    for name, ratio in kernel_ratios:
        lines.append(
            f"- {name} whole step / pure-Python path (compiled=False), medians, same run: {ratio:.3f}x"
        )
    if binding_ratio is not None:
        text = f"- daqp whole step / the same through daqp's binding, medians, same run: {binding_ratio:.3f}x"
        lines.append(text)
    if step is not None and "floor" in medians:
        lines.append(f"- daqp whole step / bare solve (floor), medians: {step / medians['floor']:.2f}x")
        if "direct" in medians:
            ratio = step / medians["direct"]
            lines.append(f"- daqp whole step / daqp's C calls alone, medians: {ratio:.2f}x")
        full_step = medians.get("daqp: whole step + full diagnostics (residual, binding)")
        if full_step is not None:
            ratio = full_step / medians["floor"]
            lines.append(f"- daqp whole step + full diagnostics / bare solve, medians: {ratio:.2f}x")
    if step is not None and "pink" in medians:
        lines.append(f"- pink / daqp whole step, medians: {medians['pink'] / step:.2f}x faster than Pink")
    if step is not None:
        lines.append(f"- head-room in a 2 ms cycle (daqp median): {2000 / step:.0f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=10_000, help="cycles per solver (default 10000)")
    parser.add_argument("--period", type=float, default=0.008, help="control period [s] (default 0.008)")
    parser.add_argument("--solvers", default=",".join(NATIVE_SOLVERS), help="comma-separated solver names")
    parser.add_argument("--out", type=Path, help="also write the Markdown report to this file")
    parser.add_argument("--config", type=Path, default=None, help="robot file (default: the packaged one)")
    args = parser.parse_args(argv)
    if args.steps < 100:
        parser.error("--steps must be at least 100")
    report = run(args.steps, args.period, tuple(s for s in args.solvers.split(",") if s), args.config)
    print(report)
    if args.out:
        args.out.write_text(report + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
