"""The sweep's report, from its rows: a Markdown summary and two PNG figures.

Per variant: books, feasible books, success (Done with the page held) among the feasible with its
95 % Wilson interval, the share of successes whose found 1P_des lies within +-15 % of the
predicted critical force, the infeasible books and whether each ended with the ``p_des_limit``
fault, joint-limit violations, the largest P_s against P_max, the failures grouped by
(reason, stage), and time. Figures: found vs predicted critical force, and the outcome over
(D, page length). Everything is computed from :class:`~qpflip.app.sweep_rows.SweepRow` s read back
from the CSV, so a resumed sweep reports every pair, not only those of the last run.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from qpflip.app import sweep_figures
from qpflip.app.sweep_rows import TOLERANCE, SweepRow, limit_fault, within_tolerance

SUMMARY_NAME = "summary.md"
FOUND_VS_PREDICTED_NAME = "found_vs_predicted.png"
OUTCOME_MAP_NAME = "outcome_map.png"


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``k / n``.

    Args:
        k: Successes, ``0 <= k <= n``.
        n: Trials; ``n = 0`` gives ``(0, 1)`` (no information).
        z: Standard-normal quantile (1.96: 95 %).

    Returns:
        ``(low, high)``, within [0, 1].

    Raises:
        ValueError: ``n < 0``, ``k`` outside ``[0, n]``, or ``z`` not finite and > 0.
    """
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if not (math.isfinite(z) and z > 0):
        raise ValueError(f"z must be finite and > 0, got {z}")
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return (low, high)


@dataclass(frozen=True)
class Rate:
    """``k`` of ``n`` with its 95 % Wilson interval."""

    k: int
    n: int

    @property
    def value(self) -> float:
        """k / n (NaN for n = 0)."""
        return self.k / self.n if self.n else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        """The 95 % Wilson interval."""
        return wilson_interval(self.k, self.n)

    def text(self) -> str:
        """``"18/20 = 90.0 % (95 % CI 69.9-97.2 %)"``, or ``"0/0"``."""
        if not self.n:
            return "0/0"
        lo, hi = self.interval
        return f"{self.k}/{self.n} = {100 * self.value:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"


@dataclass(frozen=True)
class VariantSummary:
    """The numbers of one variant.

    Attributes:
        variant: Its name. rows: Its rows (CSV order).
        success: Done and held, among the feasible books.
        within: Of the successes, those with found 1P_des within +-15 % of predicted.
        infeasible: Rows of the infeasible books. failures: (reason, stage) -> book names, for
            the feasible books that did not succeed, largest group first.
        joint_limit_violations: Total over the rows. max_p_s: Largest P_s [counts].
        p_max: The variant's P_max [counts]. above_p_max: Books whose P_s exceeded P_max.
        sim_time_s, wall_time_s: Totals over the rows [s]. errors: Rows of pairs that raised.
    """

    variant: str
    rows: tuple[SweepRow, ...]
    success: Rate
    within: Rate
    infeasible: tuple[SweepRow, ...]
    failures: dict[tuple[str, str], list[str]] = field(default_factory=dict)
    joint_limit_violations: int = 0
    max_p_s: float = math.nan
    p_max: float = math.nan
    above_p_max: tuple[str, ...] = ()
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    errors: int = 0

    @property
    def n_books(self) -> int:
        """Books of the variant."""
        return len(self.rows)

    @property
    def n_feasible(self) -> int:
        """Feasible books (predicted critical force within p_des_limit)."""
        return self.success.n

    @property
    def infeasible_limit_faults(self) -> int:
        """Infeasible books that ended with the p_des_limit fault."""
        return sum(limit_fault(r) for r in self.infeasible)

    def headline(self) -> str:
        """One line: success, 1P_des accuracy, infeasible books, safety."""
        return (
            f"{self.variant}: success {self.success.text()} of the feasible; 1P_des within "
            f"+-{100 * TOLERANCE:.0f} % {self.within.text()}; infeasible {len(self.infeasible)} "
            f"({self.infeasible_limit_faults} with the p_des_limit fault); joint-limit violations "
            f"{self.joint_limit_violations}; max P_s {_fmt(self.max_p_s, '.0f')} "
            f"(P_max {_fmt(self.p_max, '.0f')})"
        )


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "-"


def summarize_variant(variant: str, rows: Sequence[SweepRow]) -> VariantSummary:
    """The numbers of one variant's rows (see :class:`VariantSummary`)."""
    feasible = [r for r in rows if r.feasible]
    successes = [r for r in feasible if r.success]
    failures: dict[tuple[str, str], list[str]] = defaultdict(list)
    for r in feasible:
        if not r.success:
            reason = "Done, but the page was not held" if r.outcome == "done" else r.reason
            failures[(reason, r.last_stage or "-")].append(r.book)
    ordered = dict(sorted(failures.items(), key=lambda kv: (-len(kv[1]), kv[0])))
    p_s = [r.max_p_s for r in rows if math.isfinite(r.max_p_s)]
    p_max = next((r.p_max for r in rows if math.isfinite(r.p_max)), math.nan)
    return VariantSummary(
        variant=variant,
        rows=tuple(rows),
        success=Rate(len(successes), len(feasible)),
        within=Rate(sum(within_tolerance(r) for r in successes), len(successes)),
        infeasible=tuple(r for r in rows if not r.feasible),
        failures=ordered,
        joint_limit_violations=sum(r.joint_limit_violations or 0 for r in rows),
        max_p_s=max(p_s) if p_s else math.nan,
        p_max=p_max,
        above_p_max=tuple(r.book for r in rows if math.isfinite(r.max_p_s) and r.max_p_s > r.p_max),
        sim_time_s=sum(r.sim_time_s for r in rows if math.isfinite(r.sim_time_s)),
        wall_time_s=sum(r.wall_time_s for r in rows if math.isfinite(r.wall_time_s)),
        errors=sum(r.outcome == "error" for r in rows),
    )


def summarize(rows: Sequence[SweepRow]) -> list[VariantSummary]:
    """One :class:`VariantSummary` per variant, in the order the variants first appear."""
    by_variant: dict[str, list[SweepRow]] = defaultdict(list)
    for r in rows:
        by_variant[r.variant].append(r)
    return [summarize_variant(v, rs) for v, rs in by_variant.items()]


def _names(names: Sequence[str], limit: int = 12) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def esc(cell: str) -> str:
        return str(cell).replace("|", "\\|")

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def summary_markdown(
    variants: Sequence[VariantSummary],
    *,
    title: str = "Robustness sweep",
    notes: Sequence[str] = (),
    figures: Sequence[Path] = (),
) -> str:
    """The Markdown summary of the variants.

    Args:
        variants: From :func:`summarize`.
        title: The heading.
        notes: Lines printed under the heading (the command, this run's time, ...).
        figures: Figure files to link (relative names are used).

    Returns:
        The document.
    """
    pct = f"+-{100 * TOLERANCE:.0f} %"
    out = [f"# {title}", ""]
    out += [f"{n}  " for n in notes]
    out += [
        "",
        (
            "Success: the episode ended Done with the page held (in contact on every Shape Control cycle, "
            "still lifted at the end), counted among the feasible books (predicted critical force within "
            "p_des_limit). Intervals: 95 % Wilson."
        ),
        "",
    ]
    out.append(
        _md_table(
            [
                "variant",
                "books",
                "feasible",
                "success",
                f"1P_des within {pct} (of successes)",
                "infeasible: limit fault",
                "joint-limit violations",
                "max P_s (P_max)",
                "wall time [s]",
            ],
            [
                [
                    v.variant,
                    str(v.n_books),
                    str(v.n_feasible),
                    v.success.text(),
                    v.within.text(),
                    f"{v.infeasible_limit_faults}/{len(v.infeasible)}",
                    str(v.joint_limit_violations),
                    f"{_fmt(v.max_p_s, '.0f')} ({_fmt(v.p_max, '.0f')})",
                    f"{v.wall_time_s:.1f}",
                ]
                for v in variants
            ],
        )
    )
    for fig in figures:
        out += ["", f"![{fig.stem}]({fig.name})"]
    for v in variants:
        out += [
            "",
            f"## Variant `{v.variant}`",
            "",
            f"- books: {v.n_books}, feasible: {v.n_feasible}, infeasible: {len(v.infeasible)}",
            f"- success among the feasible: {v.success.text()}",
            f"- found 1P_des within {pct} of predicted, among the successes: {v.within.text()}",
            f"- joint-limit violations: {v.joint_limit_violations}",
            f"- max P_s: {_fmt(v.max_p_s, '.0f')} counts (P_max {_fmt(v.p_max, '.0f')}); above P_max: "
            + (_names(list(v.above_p_max)) if v.above_p_max else "none"),
            f"- time: {v.sim_time_s:.0f} s simulated in {v.wall_time_s:.1f} s of worker wall time",
        ]
        if v.errors:
            out.append(f"- **{v.errors} pair(s) raised an error** (outcome `error`; run again on resume)")
        out += ["", "### Failures of feasible books, by reason and stage", ""]
        if v.failures:
            out.append(
                _md_table(
                    ["reason", "stage", "count", "books"],
                    [
                        [reason, stage, str(len(books)), _names(books)]
                        for (reason, stage), books in v.failures.items()
                    ],
                )
            )
        else:
            out.append("None.")
        out += ["", "### Infeasible books", ""]
        if v.infeasible:
            out.append(
                _md_table(
                    [
                        "book",
                        "predicted [counts]",
                        "p_des_limit",
                        "outcome",
                        "reason",
                        "stage",
                        "limit fault",
                    ],
                    [
                        [
                            r.book,
                            _fmt(r.predicted_counts, ".0f"),
                            _fmt(r.p_des_limit, ".0f"),
                            r.outcome,
                            r.reason,
                            r.last_stage or "-",
                            "yes" if limit_fault(r) else "**no**",
                        ]
                        for r in v.infeasible
                    ],
                )
            )
        else:
            out.append("None.")
    return "\n".join(out) + "\n"


@dataclass(frozen=True)
class SweepReport:
    """The written report: its files and the numbers per variant."""

    summary_path: Path
    figures: tuple[Path, ...]
    variants: tuple[VariantSummary, ...]


def write_report(
    rows: Sequence[SweepRow], out: str | Path, *, title: str = "Robustness sweep", notes: Sequence[str] = ()
) -> SweepReport:
    """Write ``summary.md``, ``found_vs_predicted.png`` and ``outcome_map.png`` into ``out``.

    Args:
        rows: The sweep's rows (e.g. :func:`qpflip.app.sweep.sweep_rows`).
        out: The folder (must exist).
        title: The summary's heading.
        notes: Lines under the heading.

    Returns:
        The files and the per-variant numbers.

    Raises:
        ValueError: No rows.
    """
    if not rows:
        raise ValueError("no rows to report")
    out = Path(out)
    variants = summarize(rows)
    figures = (
        sweep_figures.plot_found_vs_predicted(variants, out / FOUND_VS_PREDICTED_NAME),
        sweep_figures.plot_outcome_map(variants, out / OUTCOME_MAP_NAME),
    )
    summary = out / SUMMARY_NAME
    summary.write_text(summary_markdown(variants, title=title, notes=notes, figures=figures))
    return SweepReport(summary, figures, tuple(variants))
