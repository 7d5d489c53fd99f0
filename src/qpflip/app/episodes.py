"""Simulated episodes end to end: one book through the controller, its judgement, its files.

Plain episodes (Press -> Rub -> Up -> Shape Control holding the page; ``qpflip sim``, ``qpflip
table1``) and Shape Control episodes with the simulated camera (the paper's Table II, sec. IV,
eq. 7-9; ``qpflip table2``, ``qpflip demo``). The controller sees only the backend's observations
(tactile frames, joints, camera frames); the page's ground truth (``backend.contact``) and the
logs are read here, after the fact, to judge the run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.app.figure_jobs import FigureJobs
from qpflip.app.plots import LogColumns, plot_first_three_stages
from qpflip.backends.base import Backend
from qpflip.backends.sim import SimBackend, SimConfig
from qpflip.config import RobotConfig, load_robot_config
from qpflip.control.controller import Controller, ControllerConfig, EpisodeResult
from qpflip.control.log import EpisodeLog
from qpflip.control.shape import ShapeControlConfig, ShapeController
from qpflip.control.stage_config import StageConfig
from qpflip.control.stages import StageMachine
from qpflip.servo.qp import QPServo
from qpflip.servo.robot import FingerRobot
from qpflip.sim.books import Book, get_book
from qpflip.sim.camera import SyntheticCamera
from qpflip.vision.markers import MarkerConfig
from qpflip.vision.sensor import ShapeSensor
from qpflip.vision.shape_features import VisionConfig

TABLE1_TOLERANCE = 0.15
"""A found 1P_des within +-15 % of the paper's value passes (issue 4)."""


@dataclass
class SimEpisode:
    """A finished simulated episode with its judgement."""

    book: Book
    result: EpisodeResult
    backend: SimBackend
    summary: dict[str, Any]
    shape_sensor: Any = None  # the vision hook of Shape Control, when one ran (last frame, fit)

    @property
    def log(self) -> EpisodeLog:
        return self.result.log


def joint_limit_violations(log: EpisodeLog, config: RobotConfig, tol: float = 1e-9) -> int:
    """Cycles x joints at which the logged joint positions left ``[q_min, q_max]``."""
    q = np.column_stack([log.column(f"q{i}") for i in range(6)])
    lim = config.limits
    return int(np.sum((q < lim.q_min - tol) | (q > lim.q_max + tol)))


def summarize(
    book: Book, result: EpisodeResult, config: RobotConfig, stage_config: StageConfig
) -> dict[str, Any]:
    """Judge an episode: 1P_des found vs Table I, stages reached, limits, force ceiling, speed."""
    log = result.log
    stages = [s for s in log.column("stage") if isinstance(s, str)]
    p_s = log.column("p_s")
    s = dict(log.summary)
    p1 = s.get("p_des_1", math.nan)
    s.update(
        {
            "book": book.name,
            "stiffness_class": book.stiffness_class,
            "robot_file": str(config.source) if config.source is not None else None,
            "paper_p_des_1": book.table_i if math.isfinite(book.table_i) else None,
            "stages_reached": list(dict.fromkeys(stages)),
            "joint_limit_violations": joint_limit_violations(log, config),
            "max_p_s": float(np.nanmax(p_s)) if np.isfinite(p_s).any() else math.nan,
            "p_max": stage_config.p_max,
            "real_time_factor": result.duration / result.wall_time if result.wall_time > 0 else math.nan,
        }
    )
    effective = [e["values"].get("p_des") for e in log.events if e["kind"] == "effective"]
    s["p_des_effective"] = effective[0] if effective else math.nan  # P_des when rubbing turned effective
    paper = s["paper_p_des_1"]
    if paper and math.isfinite(p1):
        s["p_des_1_error"] = (p1 - paper) / paper
        s["table1_pass"] = abs(s["p_des_1_error"]) <= TABLE1_TOLERANCE
    else:
        s["p_des_1_error"], s["table1_pass"] = math.nan, False
    s["p_des_effective_error"] = (s["p_des_effective"] - paper) / paper if paper else math.nan
    return s


def run_sim_episode(
    book: int | str | Book,
    *,
    robot: RobotConfig | None = None,
    stage_config: StageConfig | None = None,
    sim_config: SimConfig | None = None,
    controller_config: ControllerConfig | None = None,
    shape_controller=None,
    shape_sensor=None,
    kinematics: FingerRobot | None = None,
    progress: Callable[[float, float], None] | None = None,
    wrap_backend: Callable[[SimBackend], Backend] | None = None,
    log: EpisodeLog | None = None,
) -> SimEpisode:
    """Run one book in simulation and judge it.

    ``wrap_backend`` puts something between the simulator and the controller (the rig's delays,
    :class:`qpflip.testing.sim_delays.DelayedBackend`); ``episode.backend`` stays the simulator.
    ``log``: the (empty) log the controller records into (:class:`~qpflip.control.controller.Controller`).
    """
    book = book if isinstance(book, Book) else get_book(book)
    robot = robot or load_robot_config()
    stage_config = stage_config or StageConfig()
    kin = kinematics or FingerRobot(robot)
    backend = SimBackend(robot, book, sim_config or SimConfig(), kinematics=kin)
    servo = QPServo(robot, robot=kin.clone())
    controller = Controller(
        wrap_backend(backend) if wrap_backend is not None else backend,
        servo,
        StageMachine(stage_config, shape_controller=shape_controller),
        config=controller_config or ControllerConfig(),
        shape_sensor=shape_sensor,
        log=log,
    )
    result = controller.run(progress=progress)
    return SimEpisode(book, result, backend, summarize(book, result, robot, stage_config))


def write_episode(
    episode: SimEpisode, folder: str | Path, stem: str = "episode", figures: FigureJobs | None = None
) -> dict[str, Path]:
    """Episode log (CSV), events and summary (JSON), and the Fig. 4.2 analogue (PNG).

    Args:
        episode: The episode (its summary is merged into the log's first).
        folder: Existing output folder.
        stem: File name stem.
        figures: Where the figure is drawn (:class:`~qpflip.app.figure_jobs.FigureJobs`; by
            default in this process). A worker draws it while the CSV and JSON are written.

    Returns:
        ``{"log", "events", "summary", "figure"}`` -> path, every file written.
    """
    return resolve_paths(_write_episode(episode, Path(folder), stem, figures or FigureJobs()))


def _write_episode(
    episode: SimEpisode, folder: Path, stem: str, figures: FigureJobs
) -> dict[str, Path | Future[Path]]:
    """:func:`write_episode` with the figure left as a future: submitted first, so that a worker
    draws it while this process writes the CSV and JSON."""
    episode.log.summary.update(episode.summary)
    title = episode_title(episode.summary)
    columns = LogColumns.of(episode.log)  # the figure's columns, not the whole log, to a worker
    figure = figures.submit(plot_first_three_stages, columns, folder / f"{stem}.png", title=title)
    paths: dict[str, Path | Future[Path]] = dict(episode.log.save(folder, stem))
    paths["figure"] = figure
    return paths


def episode_title(summary: dict[str, Any]) -> str:
    """The Fig. 4.2 title of a run from its summary: ``book1 (low stiffness): done`` for a simulated
    book, ``qpflip run on HOST: done`` for the rig."""
    if "book" in summary:
        return f"{summary['book']} ({summary.get('stiffness_class')} stiffness): {summary.get('outcome')}"
    return f"qpflip run on {summary.get('robot_host', 'the rig')}: {summary.get('outcome')}"


THETA_TOLERANCE_DEG = 1.0
"""|E_Theta| within this counts as on target [deg] (issue 5)."""
X_C_TOLERANCE_PX = 3.0
"""|E_X_c| within this counts as on target [px] (issue 5)."""
REACH_LIMIT_S = 15.0
"""Both targets must be reached, and held to the end, this soon after Shape Control starts [s]."""


@dataclass(frozen=True, slots=True)
class Table2Row:
    """One row of the paper's Table II: a book (1..7 or "book3") and its shape target."""

    book: int | str
    theta_des: float
    x_c_des: float


TABLE2_ROWS: tuple[Table2Row, ...] = (Table2Row(1, 183.198, 780.0), Table2Row(3, 215.0, 979.0))
"""Paper Table II: book 1 (low stiffness) -> (183.198 deg, 780 px), book 2 (medium) -> (215.0 deg,
979 px); the medium row runs on the simulator's book 3 (Table I's first medium book)."""


def run_shape_episode(
    row: Table2Row,
    *,
    sim_config: SimConfig | None = None,
    stage_config: StageConfig | None = None,
    shape_duration: float = 20.0,
    controller_config: ControllerConfig | None = None,
    progress=None,
    record_frames: bool = False,
    **kwargs: Any,
) -> SimEpisode:
    """Run one Table II row in simulation and judge its Shape Control.

    The summary gains ``shape`` (see :func:`summarize_shape`); ``episode.shape_sensor`` keeps the
    last camera frame, its markers and fit for figures.
    """
    sim_config = replace(sim_config or SimConfig(), camera=True)
    camera = SyntheticCamera(sim_config.camera_config)
    sensor = ShapeSensor(
        VisionConfig(markers=MarkerConfig(spine_end=camera.spine_pixel())), record=record_frames
    )
    controller = ShapeController(ShapeControlConfig(row.theta_des, row.x_c_des))
    stage_config = replace(stage_config or StageConfig(), shape_duration=shape_duration)
    episode = run_sim_episode(
        row.book,
        sim_config=sim_config,
        stage_config=stage_config,
        controller_config=controller_config,
        shape_controller=controller,
        shape_sensor=sensor,
        progress=progress,
        **kwargs,
    )
    episode.summary["shape"] = summarize_shape(episode.log, row)
    return replace(episode, shape_sensor=sensor)


def shape_series(log: EpisodeLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t since Shape Control began [s], Theta [deg], X_c [px]) of every frame used in Shape."""
    t, stage = log.column("t"), log.column("stage")
    theta, x_c = log.column("theta"), log.column("x_c")
    in_shape = np.array([s == "shape" for s in stage])
    if not in_shape.any():
        return np.zeros(0), np.zeros(0), np.zeros(0)
    t0 = t[np.argmax(in_shape)]
    frame = in_shape & np.isfinite(theta) & np.isfinite(x_c)
    return t[frame] - t0, theta[frame], x_c[frame]


def settle_index(
    e_theta: np.ndarray,
    e_x_c: np.ndarray,
    theta_tol: float = THETA_TOLERANCE_DEG,
    x_c_tol: float = X_C_TOLERANCE_PX,
) -> int:
    """Index of the first frame from which both errors stay within their tolerances to the last
    frame (len(e_theta) if the last frame is outside)."""
    inside = (np.abs(e_theta) <= theta_tol) & (np.abs(e_x_c) <= x_c_tol)
    outside = np.flatnonzero(~inside)
    return 0 if outside.size == 0 else int(outside[-1]) + 1


def summarize_shape(log: EpisodeLog, row: Table2Row) -> dict[str, Any]:
    """Judge Shape Control against Table II: when both errors entered their tolerances for good,
    the errors at the end (median of the last second of frames), the worst error after reaching,
    and pass = reached within :data:`REACH_LIMIT_S` and held to the end of the stage."""
    t, theta, x_c = shape_series(log)
    e_theta, e_x = theta - row.theta_des, x_c - row.x_c_des
    out: dict[str, Any] = {
        "theta_des": row.theta_des,
        "x_c_des": row.x_c_des,
        "frames": int(t.size),
        "shape_time_s": float(t[-1]) if t.size else 0.0,
    }
    if t.size == 0:
        return {
            **out,
            "reached_s": math.nan,
            "pass": False,
            "final_e_theta": math.nan,
            "final_e_x_c": math.nan,
            "max_e_theta_after": math.nan,
            "max_e_x_c_after": math.nan,
        }
    first_good = settle_index(e_theta, e_x)
    reached = float(t[first_good]) if first_good < t.size else math.nan
    last = t >= t[-1] - 1.0
    after = slice(first_good, None)
    out.update(
        {
            "reached_s": reached,
            "final_theta": float(np.median(theta[last])),
            "final_x_c": float(np.median(x_c[last])),
            "final_e_theta": float(np.median(e_theta[last])),
            "final_e_x_c": float(np.median(e_x[last])),
            "max_e_theta_after": float(np.max(np.abs(e_theta[after]))) if first_good < t.size else math.nan,
            "max_e_x_c_after": float(np.max(np.abs(e_x[after]))) if first_good < t.size else math.nan,
        }
    )
    held_long_enough = t[-1] >= REACH_LIMIT_S
    out["pass"] = bool(math.isfinite(reached) and reached <= REACH_LIMIT_S and held_long_enough)
    return out


def write_shape_episode(
    episode: SimEpisode, folder: str | Path, stem: str, figures: FigureJobs | None = None
) -> dict[str, Path]:
    """The episode's files (:func:`~qpflip.app.episodes.write_episode`) and, when Shape Control
    ran, the Fig. 5.1 analogue (``<stem>_shape.png``: Theta and X_c against time, the last camera
    frame with its fit). ``figures`` as in :func:`write_episode` (two figures: two workers draw
    them side by side)."""
    return resolve_paths(submit_episode_files(episode, folder, stem, figures or FigureJobs(), shape=True))


def submit_episode_files(
    episode: SimEpisode, folder: str | Path, stem: str, figures: FigureJobs, shape: bool = False
) -> dict[str, Path | Future[Path]]:
    """:func:`write_episode` (``shape`` False) or :func:`write_shape_episode` (True) with each
    figure left as a future of its path: the figures are submitted first, then the CSV and JSON
    written here, so that workers draw while this process writes, and, if the caller resolves
    the futures later (``Future.result()``), while it runs the next episode."""
    folder = Path(folder)
    shape_figure: Future[Path] | None = None
    s = episode.summary.get("shape") if shape else None
    if s and s["frames"]:  # Shape Control ran and saw frames (else no empty figure)
        from qpflip.app.plots import plot_shape_control
        from qpflip.vision.debug import draw_shape_debug

        sensor, frame = episode.shape_sensor, None
        if sensor is not None and sensor.last_image is not None:
            frame = draw_shape_debug(sensor.last_image, sensor.last_detection, sensor.last)
        args = shape_figure_args(episode.log, s, folder / f"{stem}_shape.png", episode.book.name, frame)
        shape_figure = figures.submit(plot_shape_control, *args)
    paths = _write_episode(episode, folder, stem, figures)
    if shape_figure is not None:
        paths["shape_figure"] = shape_figure
    return paths


def resolve_paths(paths: dict[str, Path | Future[Path]]) -> dict[str, Path]:
    """Every path of :func:`submit_episode_files`, each figure's once it is written (a worker's
    exception is raised here)."""
    return {k: v.result() if isinstance(v, Future) else v for k, v in paths.items()}


def plot_shape_figure(
    log: EpisodeLog, shape: dict[str, Any], path: str | Path, name: str, frame: np.ndarray | None = None
) -> Path:
    """The Fig. 5.1 analogue of a Shape Control episode from its log and the summary's ``shape``
    (:func:`summarize_shape`), with the camera frame when there is one (a replot has none)."""
    from qpflip.app.plots import plot_shape_control

    return plot_shape_control(*shape_figure_args(log, shape, path, name, frame))


def shape_figure_args(
    log: EpisodeLog, shape: dict[str, Any], path: str | Path, name: str, frame: np.ndarray | None = None
) -> tuple[Any, ...]:
    """The arguments of :func:`qpflip.app.plots.plot_shape_control` for :func:`plot_shape_figure`
    (plain arrays and values: what a figure worker is sent instead of the whole log)."""
    t, theta, x_c = shape_series(log)
    reached = shape["reached_s"]
    reached_ok = reached is not None and math.isfinite(reached)
    verdict = f"reached at {reached:.1f} s" if reached_ok else "not reached"
    title = (
        f"{name}: target ({shape['theta_des']:g} deg, {shape['x_c_des']:g} px), {verdict}, "
        f"{'pass' if shape['pass'] else 'FAIL'}"
    )
    return (
        t,
        theta,
        x_c,
        shape["theta_des"],
        shape["x_c_des"],
        path,
        frame,
        (THETA_TOLERANCE_DEG, X_C_TOLERANCE_PX),
        REACH_LIMIT_S,
        title,
    )
