"""Simulated episodes end to end: one book through the controller, its summary, its files.

Used by ``qpflip demo``, ``qpflip sim``, ``qpflip table1`` and the end-to-end tests. The
controller sees only the backend's observations; the page's ground truth (``backend.contact``)
and the joint trajectory are read here, after the fact, to judge the run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.backends.sim import SimBackend, SimConfig
from qpflip.config import RobotConfig, load_robot_config
from qpflip.control.controller import Controller, ControllerConfig, EpisodeResult
from qpflip.control.log import EpisodeLog
from qpflip.app.plots import plot_first_three_stages
from qpflip.servo.robot import FingerRobot
from qpflip.servo.qp import QPServo
from qpflip.sim.books import Book, get_book
from qpflip.control.stage_config import StageConfig
from qpflip.control.stages import StageMachine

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


def summarize(book: Book, result: EpisodeResult, config: RobotConfig, stage_config: StageConfig) -> dict[str, Any]:
    """Judge an episode: 1P_des found vs Table I, stages reached, limits, force ceiling, speed."""
    log = result.log
    stages = [s for s in log.column("stage") if isinstance(s, str)]
    p_s = log.column("p_s")
    s = dict(log.summary)
    p1 = s.get("p_des_1", math.nan)
    s.update({
        "book": book.name, "stiffness_class": book.stiffness_class,
        "paper_p_des_1": book.table_i if math.isfinite(book.table_i) else None,
        "stages_reached": list(dict.fromkeys(stages)),
        "joint_limit_violations": joint_limit_violations(log, config),
        "max_p_s": float(np.nanmax(p_s)) if np.isfinite(p_s).any() else math.nan,
        "p_max": stage_config.p_max,
        "real_time_factor": result.duration / result.wall_time if result.wall_time > 0 else math.nan,
    })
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


def run_sim_episode(book: int | str | Book, *, robot: RobotConfig | None = None,
                    stage_config: StageConfig | None = None, sim_config: SimConfig | None = None,
                    controller_config: ControllerConfig | None = None, shape_controller=None,
                    shape_sensor=None, kinematics: FingerRobot | None = None,
                    progress: Callable[[float, float], None] | None = None) -> SimEpisode:
    """Run one book in simulation and judge it."""
    book = book if isinstance(book, Book) else get_book(book)
    robot = robot or load_robot_config()
    stage_config = stage_config or StageConfig()
    kin = kinematics or FingerRobot(robot)
    backend = SimBackend(robot, book, sim_config or SimConfig(), kinematics=kin)
    servo = QPServo(robot, robot=kin.clone())
    controller = Controller(backend, servo, StageMachine(stage_config, shape_controller=shape_controller),
                            config=controller_config or ControllerConfig(), shape_sensor=shape_sensor)
    result = controller.run(progress=progress)
    return SimEpisode(book, result, backend, summarize(book, result, robot, stage_config))


def write_episode(episode: SimEpisode, folder: str | Path, stem: str = "episode") -> dict[str, Path]:
    """Episode log (CSV), events and summary (JSON), and the Fig. 4.2 analogue (PNG)."""
    folder = Path(folder)
    episode.log.summary.update(episode.summary)
    paths = episode.log.save(folder, stem)
    title = f"{episode.book.name} ({episode.book.stiffness_class} stiffness): {episode.result.outcome}"
    paths["figure"] = plot_first_three_stages(episode.log, folder / f"{stem}.png", title=title)
    return paths
