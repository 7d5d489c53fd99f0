"""The mock contact model of the page: books, the page model and its regimes, the elastica tables,
the pad, the taxels and the synthetic camera (docs/page_model.md). Used by ``qpflip.backends.sim``;
the controller never imports it.
"""

from qpflip.sim.books import BOOKS, Book, BookRanges, get_book, random_book, random_books
from qpflip.sim.feasibility import Feasibility, feasibility, predicted_critical_counts
from qpflip.sim.page import ContactState, PageConfig, PageModel, critical_press_force

__all__ = [
    "BOOKS",
    "Book",
    "BookRanges",
    "ContactState",
    "Feasibility",
    "PageConfig",
    "PageModel",
    "critical_press_force",
    "feasibility",
    "get_book",
    "predicted_critical_counts",
    "random_book",
    "random_books",
]
