"""Task references: the twist layout and the sign rules of tasks.py."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpflip.errors import NonFiniteInputError
from qpflip.servo.tasks import TASK_ROWS, TaskReferences


def test_twist_layout():
    xi = TaskReferences(v_t=1.0, v_v=2.0, omega_x=3.0).twist()
    assert TASK_ROWS == ("v_x", "v_y", "v_z", "w_x", "w_y", "w_z")
    assert xi.tolist() == [0.0, 1.0, 2.0, 3.0, 0.0, 0.0]


def test_twist_writes_into_a_buffer_and_refuses_non_finite():
    buf = np.full(6, 7.0)
    assert TaskReferences(0.5).twist(buf) is buf
    assert buf.tolist() == [0, 0.5, 0, 0, 0, 0]
    for bad in (TaskReferences(np.nan), TaskReferences(0, np.inf), TaskReferences(0, 0, -np.inf)):
        assert not bad.is_finite()
        with pytest.raises(NonFiniteInputError):
            bad.twist()


def test_positive_omega_x_unloads_the_left_half_of_the_pad():
    """Left columns sit at -y_F; a positive rotation about x_F moves them toward -z_F (out of the object)."""
    left_taxel = np.array([0.0, -0.007, 0.0])
    right_taxel = np.array([0.0, 0.007, 0.0])
    rotation = pin.exp3(np.array([0.01, 0.0, 0.0]))
    assert (rotation @ left_taxel)[2] < 0 < (rotation @ right_taxel)[2]
