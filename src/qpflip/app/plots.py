"""The paper's figures from an episode log (matplotlib, Agg backend: no display needed).

:func:`plot_first_three_stages` reproduces Fig. 4.2: (a) E_Pdif and alpha (eq. 3-4),
(b) E_Ps and the finger height z (eq. 5-6), (c) mu = T_s / P_s, (d) P_des and delta_alpha
(the adaptive determination of 1P_des and 3P_des), each with the stages shaded.
:func:`plot_shape_control` reproduces Fig. 5.1: Theta and X_c against time with their targets,
and the camera frame with the fitted curve.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

FIG42_COLUMNS = ("t", "stage", "p_s", "p_des", "p_dif", "alpha", "finger_z", "mu", "delta_alpha")
"""The log columns :func:`plot_first_three_stages` reads."""


class ColumnSource(Protocol):
    """Anything with named columns: an :class:`~qpflip.control.log.EpisodeLog`, or :class:`LogColumns`."""

    def column(self, name: str) -> np.ndarray: ...


@dataclass(frozen=True)
class LogColumns:
    """Some columns of an episode log, as arrays by name: what a figure worker is sent instead of
    the whole log (a few arrays pickle in milliseconds, and the worker need not import the
    control layer to read them)."""

    columns: dict[str, np.ndarray]

    @classmethod
    def of(cls, log: ColumnSource, names: tuple[str, ...] = FIG42_COLUMNS) -> LogColumns:
        """The columns ``names`` of ``log``."""
        return cls({name: log.column(name) for name in names})

    def column(self, name: str) -> np.ndarray:
        """One column (KeyError naming the columns held, for one not taken)."""
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"column {name!r} was not taken (held: {sorted(self.columns)})") from None


STAGE_COLOURS = {
    "press": "#dbe9f6",
    "rub": "#fde0c5",
    "return": "#fff5b8",
    "up": "#d9f0d3",
    "shape": "#eadcf2",
    "done": "#eeeeee",
    "fault": "#f8c8c8",
    "stopping": "#c8c8c8",
}


def _shade_stages(ax, t: np.ndarray, stages: np.ndarray) -> None:
    """Shade each run of one stage over its time span (full height), behind the curves: one
    collection of rectangles per axis (an ``axvspan`` per run cost ~2.5 ms each, ~35 runs per
    panel in a Rub with 11 trials)."""
    from matplotlib.collections import PolyCollection

    if t.size == 0:
        return
    spans, colours = [], []
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or stages[i] != stages[start]:
            x0, x1 = float(t[start]), float(t[min(i, len(t) - 1)])
            spans.append(((x0, 0.0), (x0, 1.0), (x1, 1.0), (x1, 0.0)))
            colours.append(STAGE_COLOURS.get(str(stages[start]), "#ffffff"))
            start = i
    # x in data, y in axes coordinates (as axvspan); the spans count in the x limits (as axvspan).
    ax.add_collection(
        PolyCollection(
            spans,
            facecolors=colours,
            edgecolors="none",
            linewidths=0,
            zorder=0,
            transform=ax.get_xaxis_transform(),
        ),
        autolim=True,
    )


STAGE_LABELS = {
    "press": "Press",
    "rub": "Rub",
    "return": "Return",
    "up": "Up",
    "shape": "Shape Control",
    "done": "Done",
    "fault": "Fault",
    "stopping": "stopping (arm brought to rest)",
}


FIG42_MARGINS = {"left": 0.093, "right": 0.905, "bottom": 0.058, "top": 0.883, "hspace": 0.13}
"""Fig. 4.2's subplot parameters, fixed: what ``tight_layout`` chose for the demo and Table II
logs of books 1 and 3 and a ``qpflip sim`` log of book 3 (left 0.0926, right 0.9149-0.9255,
bottom 0.0581, top 0.8833, hspace 0.104-0.129), widened by about one tick character on the right.
The layout pass measured every tick label by drawing the axes once more: ~0.4 s of the ~0.9 s
figure (issue 15)."""


def _save(fig, path: str | Path, title: str, top: float = 1.0, margins: dict | None = None) -> Path:
    """Title, lay out (the axes below ``top``, a fraction of the height; or at the fixed
    ``margins``, subplot parameters), write as PNG at the figure's own dpi, close.

    The figure is created at the dpi it is written at: the layout pass then measures the text at
    that resolution and the drawing reuses those measurements (~0.3 s less per figure than a
    layout at 100 dpi written at 110).
    """
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    if margins is None:
        fig.tight_layout(rect=(0.0, 0.0, 1.0, top))
    else:
        fig.subplots_adjust(**margins)
    path = Path(path)
    # zlib level 1: the same pixels as the default level 6, written ~4x faster (files ~1.5x larger)
    fig.savefig(path, dpi=fig.dpi, pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path


def _twin(ax, t, y, label, colour):
    other = ax.twinx()
    other.plot(t, y, color=colour, lw=1.0)
    other.set_ylabel(label, color=colour)
    other.tick_params(axis="y", colors=colour)
    return other


def plot_first_three_stages(log: ColumnSource, path: str | Path, title: str = "") -> Path:
    """Write the Fig. 4.2 analogue as a PNG and return its path (``log``: an episode log, or its
    :data:`FIG42_COLUMNS` as :class:`LogColumns`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log.column("t")
    stages = log.column("stage")
    p_s, p_des = log.column("p_s"), log.column("p_des")
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True, dpi=110)
    panels = [
        ("(a) E_Pdif [counts]", log.column("p_dif"), "alpha [deg]", np.degrees(log.column("alpha"))),
        ("(b) E_Ps = P_s - P_des [counts]", p_s - p_des, "z finger [mm]", 1e3 * log.column("finger_z")),
        ("(c) mu = T_s / P_s", log.column("mu"), None, None),
        ("(d) P_des [counts]", p_des, "delta_alpha [deg]", np.degrees(log.column("delta_alpha"))),
    ]
    for ax, (label, y, label2, y2) in zip(axes, panels):
        _shade_stages(ax, t, stages)
        ax.plot(t, y, color="tab:blue", lw=1.0)
        ax.set_ylabel(label, color="tab:blue")
        ax.grid(alpha=0.3)
        if y2 is not None:
            _twin(ax, t, y2, label2, "tab:red")
    axes[-1].set_xlabel("t [s]")
    # The legend of the stage shading sits above the panels (not over a curve) and names only the
    # stages this run went through, the grey end bands included (Done, and bringing the arm to rest).
    seen = {str(x) for x in stages}
    names = [n for n in STAGE_COLOURS if n in seen] or list(STAGE_COLOURS)[:5]
    handles = [plt.Rectangle((0, 0), 1, 1, color=STAGE_COLOURS[n], ec="0.6", lw=0.5) for n in names]
    fig.legend(
        handles,
        [STAGE_LABELS[n] for n in names],
        loc="upper center",
        bbox_to_anchor=(0.5, 0.965),
        ncol=min(len(names), 8),
        fontsize=8,
        frameon=False,
        title="stage (background shading)",
        title_fontsize=8,
    )
    return _save(fig, path, title or "Press, Rub, Up (paper Fig. 4.2 analogue)", margins=FIG42_MARGINS)


def plot_shape_control(
    t: np.ndarray,
    theta: np.ndarray,
    x_c: np.ndarray,
    theta_des: float,
    x_c_des: float,
    path: str | Path,
    frame_bgr: np.ndarray | None = None,
    tolerances: tuple[float, float] = (1.0, 3.0),
    reach_limit: float = 15.0,
    title: str = "",
) -> Path:
    """Write the paper's Fig. 5.1 analogue: Theta and X_c (eq. 7) of every frame against time in
    Shape Control with their targets and tolerance bands, and a camera frame (BGR, e.g. with the
    fit drawn by :func:`qpflip.vision.debug.draw_shape_debug`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 6.5), dpi=100)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.1))
    for k, (y, target, tol, label) in enumerate(
        [(theta, theta_des, tolerances[0], "Theta [deg]"), (x_c, x_c_des, tolerances[1], "X_c [px]")]
    ):
        ax = fig.add_subplot(grid[k, 0])
        ax.axhspan(target - tol, target + tol, color="tab:green", alpha=0.2, lw=0)
        ax.axhline(target, color="tab:green", lw=1.0, label=f"target {target:g}")
        ax.axvline(reach_limit, color="0.5", lw=0.8, ls="--", label=f"{reach_limit:g} s")
        ax.plot(t, y, color="tab:blue", lw=1.2, label="measured (each frame)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if k == 1:
            ax.set_xlabel("t in Shape Control [s]")
    ax = fig.add_subplot(grid[:, 1])
    if frame_bgr is not None:
        ax.imshow(frame_bgr[..., ::-1])
        ax.set_title("last camera frame: markers, Bezier fit, control polygon", fontsize=9)
    else:
        ax.text(0.5, 0.5, "camera frame not recorded in the log", ha="center", va="center", color="0.4")
    ax.set_axis_off()
    return _save(fig, path, title or "Shape Control (paper Fig. 5.1 analogue)")
