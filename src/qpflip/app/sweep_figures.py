"""The sweep's figures: found vs predicted critical force, and the outcome over (D, length)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from qpflip.app.sweep_rows import TOLERANCE, outcome_label

if TYPE_CHECKING:
    from qpflip.app.sweep_report import VariantSummary
from qpflip.app.sweep_rows import SweepRow

# --- figures ------------------------------------------------------------------------------------
_FIXED_STYLES = {"done, held": ("#2ca02c", "o"), "done, page not held": ("#bcbd22", "s")}


_COLOURS = ["#d62728", "#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f"]


_MARKERS = ["^", "v", "D", "P", "X", "<", ">", "*"]


def _styles(rows: Sequence[SweepRow]) -> dict[str, tuple[str, str]]:
    """Label -> (colour, marker), the same in every panel of both figures: the two Done classes
    fixed (green, olive), the other outcomes by frequency."""
    counts = Counter(outcome_label(r) for r in rows)
    styles = {lab: style for lab, style in _FIXED_STYLES.items() if lab in counts}
    others = [lab for lab, _ in counts.most_common() if lab not in styles]
    n = len(_COLOURS)
    styles.update({lab: (_COLOURS[i % n], _MARKERS[i % n]) for i, lab in enumerate(others)})
    return styles


def _new_figure(n_panels: int, width: float, height: float):
    from matplotlib.figure import Figure

    cols = min(n_panels, 3)
    rows = math.ceil(n_panels / cols)
    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, axes


def plot_found_vs_predicted(variants: Sequence[VariantSummary], path: Path) -> Path:
    """Found 1P_des against the predicted critical force, a panel per variant: the y = x line, the
    +-15 % band, P_des limit, colour and marker by outcome; books without a found 1P_des on the
    bottom edge.

    Args:
        variants: From :func:`summarize`.
        path: The PNG to write.

    Returns:
        ``path``.
    """
    all_rows = [r for v in variants for r in v.rows]
    styles = _styles(all_rows)
    fig, axes = _new_figure(len(variants), 6.4, 5.4)
    xs = [r.predicted_counts for r in all_rows if math.isfinite(r.predicted_counts)]
    ys = [r.found_p_des_1 for r in all_rows if math.isfinite(r.found_p_des_1)]
    limits = [r.p_des_limit for r in all_rows if math.isfinite(r.p_des_limit)]
    top = max([*xs, *ys, *limits, 1000.0]) * 1.06  # the limit line always in view
    for ax, v in zip(axes, variants, strict=False):
        ax.fill_between(
            [0, top],
            [0, (1 - TOLERANCE) * top],
            [0, (1 + TOLERANCE) * top],
            color="0.88",
            label=f"+-{100 * TOLERANCE:.0f} % of predicted",
            zorder=0,
        )
        ax.plot([0, top], [0, top], color="0.35", lw=1, label="found = predicted", zorder=1)
        if math.isfinite(v.rows[0].p_des_limit):
            ax.axvline(v.rows[0].p_des_limit, color="0.2", ls="--", lw=1, label="p_des_limit")
        for lab, (colour, marker) in styles.items():
            rows = [r for r in v.rows if outcome_label(r) == lab]
            if not rows:
                continue
            found = [r.found_p_des_1 if math.isfinite(r.found_p_des_1) else 0.0 for r in rows]
            ax.scatter(
                [r.predicted_counts for r in rows],
                found,
                c=colour,
                marker=marker,
                s=46,
                edgecolors="black",
                linewidths=0.5,
                label=f"{lab} ({len(rows)})",
                zorder=3,
            )
        ax.set_xlim(0, top)
        ax.set_ylim(-0.03 * top, top)
        ax.set_xlabel("predicted critical force [counts]")
        ax.set_ylabel("found 1P_des [counts] (0: none found)")
        ax.set_title(
            f"{v.variant}: success {v.success.k}/{v.success.n} feasible, "
            f"{v.within.k}/{v.within.n} within +-{100 * TOLERANCE:.0f} %",
            fontsize=10,
        )
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path, dpi=110)
    return path


def plot_outcome_map(variants: Sequence[VariantSummary], path: Path) -> Path:
    """The outcome over bending stiffness D (log) and page length, a panel per variant; the
    infeasible books ringed.

    Args:
        variants: From :func:`summarize`.
        path: The PNG to write.

    Returns:
        ``path``.
    """
    all_rows = [r for v in variants for r in v.rows]
    styles = _styles(all_rows)
    fig, axes = _new_figure(len(variants), 6.4, 5.8)
    for ax, v in zip(axes, variants, strict=False):
        for lab, (colour, marker) in styles.items():
            rows = [r for r in v.rows if outcome_label(r) == lab]
            if rows:
                ax.scatter(
                    [r.bending_stiffness for r in rows],
                    [r.length for r in rows],
                    c=colour,
                    marker=marker,
                    s=52,
                    edgecolors="black",
                    linewidths=0.5,
                    label=f"{lab} ({len(rows)})",
                    zorder=3,
                )
        infeasible = list(v.infeasible)
        if infeasible:
            ax.scatter(
                [r.bending_stiffness for r in infeasible],
                [r.length for r in infeasible],
                s=190,
                facecolors="none",
                edgecolors="black",
                linewidths=1.2,
                zorder=2,
                label=f"infeasible: predicted > p_des_limit ({len(infeasible)})",
            )
        ax.set_xscale("log")
        ax.margins(0.08)  # markers at the edges of the (D, length) box stay whole
        ax.set_xlabel("bending stiffness per width D [N m] (log)")
        ax.set_ylabel("page length [m]")
        ax.set_title(f"{v.variant}: outcome over (D, length)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        # below the axes: the books fill the whole (D, length) box
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.savefig(path, dpi=110)
    return path
