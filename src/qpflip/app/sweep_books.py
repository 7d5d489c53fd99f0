"""Where a sweep's books come from: the seven presets, random books from the physical ranges, or a TOML
file of ``[[book]]`` tables (strict: unknown keys and wrong types are errors)."""

from __future__ import annotations

from pathlib import Path

from qpflip.errors import ConfigError
from qpflip.sim.books import BOOKS, Book, random_books
from qpflip.tables import build_dataclass, did_you_mean, read_toml

BOOK_FILE_EXTRA_KEYS = ("predicted_counts", "observed")
"""Keys a book file may hold besides :class:`Book` fields (notes, ignored)."""


# --- book sources -------------------------------------------------------------------------------
def preset_books() -> list[Book]:
    """The seven books of the paper's Table I (:data:`qpflip.sim.books.BOOKS`)."""
    return list(BOOKS.values())


def sweep_random_books(n: int, seed: int) -> list[Book]:
    """``n`` random books of generator ``seed`` (:func:`qpflip.sim.books.random_books`).

    Raises:
        ConfigError: ``n < 1`` or ``seed < 0``.
    """
    if n < 1 or seed < 0:
        raise ConfigError(f"need at least one random book and a seed >= 0, got n={n}, seed={seed}")
    return random_books(n, seed)


def load_books_file(path: str | Path) -> list[Book]:
    """The books of a TOML file: a ``[[book]]`` array of tables with :class:`Book` fields.

    ``predicted_counts`` and ``observed`` (notes, as in ``random24.toml``) are allowed and ignored;
    ``table_i`` is optional.

    Args:
        path: The book file.

    Returns:
        The books, in file order.

    Raises:
        ConfigError: The file is missing or not TOML; no ``[[book]]`` tables; an unknown key
            (with a "did you mean"); a missing key or a value of the wrong type (naming the book
            and the key); a book outside the physical ranges; two books with one name.
    """
    p = Path(path)
    data = read_toml(p, "book file")
    for key in data:
        if key != "book":
            raise ConfigError(
                f"{p}: unknown top-level key {key!r}{did_you_mean(key, ['book'])} "
                "(a book file holds [[book]] tables)"
            )
    tables = data.get("book")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"{p}: no books; write one [[book]] table per book (Book fields as keys)")
    books: list[Book] = []
    for i, table in enumerate(tables, 1):
        label = f"book {table['name']!r}" if isinstance(table.get("name"), str) else f"book #{i}"
        book = build_dataclass(Book, table, where=f"{p}: {label}", ignore=BOOK_FILE_EXTRA_KEYS)
        if any(b.name == book.name for b in books):
            raise ConfigError(f"{p}: book name {book.name!r} is used twice; names key the sweep's rows")
        books.append(book)
    return books
