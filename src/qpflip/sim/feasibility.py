"""Whether a book can be flipped within the stage machine's force budget (its label).

The label compares the page model's closed-form critical press force at the nominal press
point (:func:`qpflip.sim.page.critical_press_force`, docs/page_model.md) with the stage
machine's ``p_des_limit``. It is simulator truth: sweeps use it to judge outcomes, never the
controller.
"""

from __future__ import annotations

from dataclasses import dataclass

from qpflip.sim.books import Book
from qpflip.sim.page import critical_press_force
from qpflip.sim.taxels import COUNTS_PER_NEWTON


@dataclass(frozen=True, slots=True)
class Feasibility:
    """A book's predicted critical force against a force budget.

    Attributes:
        predicted_counts: critical_press_force(book) in raw taxel counts.
        p_des_limit: The budget it was compared with [counts].
        feasible: ``predicted_counts <= p_des_limit``.
    """

    predicted_counts: float
    p_des_limit: float
    feasible: bool


def predicted_critical_counts(book: Book) -> float:
    """The model's critical press force at the nominal press point [raw counts]."""
    return critical_press_force(book) * COUNTS_PER_NEWTON


def feasibility(book: Book, p_des_limit: float) -> Feasibility:
    """Label ``book`` feasible when its predicted critical force is within ``p_des_limit``."""
    predicted = predicted_critical_counts(book)
    return Feasibility(predicted, p_des_limit, predicted <= p_des_limit)
