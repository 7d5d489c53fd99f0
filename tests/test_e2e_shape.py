"""Table II end to end in simulation: Shape Control with the simulated camera (paper sec. IV).

Each row runs Press -> Rub -> Up as in Table I, then Shape Control with camera frames rendered
from the page model, the marker detector, the Bezier fit and the shape controller (eq. 7-9).
The controller sees only frames and the pad; the judgement reads the logged (Theta, X_c).
"""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.app.episodes import (
    REACH_LIMIT_S,
    TABLE2_ROWS,
    THETA_TOLERANCE_DEG,
    X_C_TOLERANCE_PX,
    run_shape_episode,
    settle_index,
    shape_series,
    write_shape_episode,
)


def test_settle_index_is_the_start_of_the_final_run_inside_the_tolerances():
    e_theta = np.array([5.0, 0.5, 2.0, 0.2, 0.1, 0.3])
    e_x = np.array([0.0, 0.0, 0.0, 4.0, 1.0, -2.9])
    assert settle_index(e_theta, e_x) == 4
    assert settle_index(np.zeros(3), np.zeros(3)) == 0
    assert settle_index(np.array([0.0, 2.0]), np.zeros(2)) == 2  # last frame outside: never


@pytest.mark.parametrize("row", TABLE2_ROWS, ids=["book1-low", "book3-medium"])
def test_table2_target_reached_within_15_s_and_held(row, ur5_config, ur5_robot, tmp_path):
    episode = run_shape_episode(row, robot=ur5_config, kinematics=ur5_robot)
    s, sh = episode.summary, episode.summary["shape"]
    assert s["outcome"] == "done", (s["outcome"], s["reason"])
    assert sh["pass"], sh
    assert sh["reached_s"] <= REACH_LIMIT_S
    assert sh["shape_time_s"] >= REACH_LIMIT_S  # held past the limit, to the end of the stage
    assert sh["max_e_theta_after"] <= THETA_TOLERANCE_DEG and sh["max_e_x_c_after"] <= X_C_TOLERANCE_PX
    t, theta, x_c = shape_series(episode.log)
    assert t.size >= 0.9 * 30.0 * sh["shape_time_s"]  # about every 30 fps frame was used
    # the target is not where Shape Control started: the loops moved the page there
    assert (
        abs(theta[0] - row.theta_des) > 3 * THETA_TOLERANCE_DEG
        or abs(x_c[0] - row.x_c_des) > 10 * X_C_TOLERANCE_PX
    )
    assert s["joint_limit_violations"] == 0
    assert s["max_p_s"] <= s["p_max"]
    assert episode.backend.contact.separated  # the page is still held off the block
    paths = write_shape_episode(episode, tmp_path, "row")
    for key in ("figure", "shape_figure"):
        assert paths[key].stat().st_size > 10_000, key  # Fig. 4.2 and Fig. 5.1 analogues
    assert (tmp_path / "row_summary.json").read_text().count('"reached_s"') == 1
