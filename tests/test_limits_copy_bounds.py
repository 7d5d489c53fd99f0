"""JointVelocityBox.copy_bounds: copies of the last (lb, ub) that later calls do not change."""

import numpy as np

from qpflip.config import load_robot_config
from qpflip.servo.limits import JointVelocityBox


def test_copy_bounds_equals_the_last_box_and_is_detached():
    cfg = load_robot_config()
    box = JointVelocityBox(cfg.limits, cfg.period)
    lb, ub = box.compute(cfg.q_nominal, np.full(6, 0.05))
    lb_c, ub_c = box.copy_bounds()
    np.testing.assert_array_equal(lb_c, lb)
    np.testing.assert_array_equal(ub_c, ub)
    before = lb_c.copy(), ub_c.copy()
    box.compute(cfg.q_nominal, np.full(6, -0.05))  # overwrites the box's own buffers
    np.testing.assert_array_equal(lb_c, before[0])
    np.testing.assert_array_equal(ub_c, before[1])
    assert not np.array_equal(lb_c, box.lb)
