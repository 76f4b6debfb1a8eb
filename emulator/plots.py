"""Figure layout shared by the report's plots and ``drive-emulator compare``.

Pure functions from trace columns (numpy arrays, SI units) to matplotlib
``Figure`` objects; nothing here reads or writes files, and nothing uses
pyplot (no process-wide figure state). Sizes are fixed in inches at a fixed
dpi, so that the pixel position of every time on the time axes is known
before the figure is drawn: event labels are then laid out in pixels,
measured with ``Text.get_window_extent(renderer)``, in a label band above the
plot where they can neither cover the data nor each other.

Units as the plots write them: ``rpm``, ``rad/s``, ``N·m``, ``A``, ``Wb``, ``s``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: figure width, in; dots per inch of the PNGs
FIG_WIDTH_IN = 9.0
DPI = 100
#: margins around the time-axis panels, in: the right one holds the legends
LEFT_IN, RIGHT_IN = 0.85, 1.45
TITLE_IN, XLABEL_IN = 0.32, 0.48
#: vertical gap between stacked panels that share the time axis, in
STACK_GAP_IN = 0.12
#: font size of the event labels, pt
LABEL_FONT = 7.0
#: horizontal gap between two labels of one band row, px; labels at times
#: closer than MERGE_PX on the axis become one label ("load step / fault onset")
LABEL_PAD_PX = 4.0
MERGE_PX = 3.0
#: gid of every event label: what tests and readers of a figure look for
LABEL_GID = "event-label"
#: zoom window around an event, s before and after it
ZOOM_BEFORE_S, ZOOM_AFTER_S = 0.1, 0.6
ZOOM_IN = 2.0  # height of the zoom row (title, panel, axis label), in
ZOOM_GAP_IN = 0.28  # between the time axis's label and the zoom row, in
ZOOM_HGAP_IN = 0.6  # between two zoom panels, in


@dataclass(frozen=True)
class Mark:
    """One labelled time on the time axis.

    Parameters
    ----------
    t : float
        Time, s.
    label : str
        Short label drawn in the band (``"load step"``).
    color : str
        Colour of the label and of its line across the panels.
    """

    t: float
    label: str
    color: str = "dimgrey"


@dataclass(frozen=True)
class Placed:
    """Where :func:`stack_labels` put one label: left edge (px) and band row (0 = lowest)."""

    left: float
    row: int


def stack_labels(anchors: Sequence[float], widths: Sequence[float], hi: float,
                 pad: float = LABEL_PAD_PX) -> list[Placed]:
    """Lay out labels as flags in rows of a band: none overlaps another or a leader.

    Each label hangs on a vertical leader from the plot's top edge at its
    anchor. A label starts at its anchor and extends to the right (or, when
    that would pass *hi*, ends at it); it goes into the lowest row where it
    overlaps no label of that row, no leader of a higher label passes
    through it, and its own leader crosses no label of a lower row. Greedy
    and deterministic: the same anchors and widths give the same layout.
    Labels that end at *hi* (flipped to the left of their anchor) can cover
    an anchor left of theirs in every row: that one label's leader then
    runs behind the flipped one, the only rule given up, and only then.

    Parameters
    ----------
    anchors : Sequence[float]
        x of each label's time, px, at least *pad* apart (merge closer ones).
    widths : Sequence[float]
        Width of each label, px.
    hi : float
        Rightmost x a label may reach, px.
    pad : float
        Free space kept around labels and leaders, px.

    Returns
    -------
    list[Placed]
        One per label, in the order given.
    """
    n = len(anchors)
    order = sorted(range(n), key=lambda i: -anchors[i])  # right to left: leaders stay clear
    spans: dict[int, tuple[float, float, int]] = {}  # i -> (left, right, row)
    out: list[Placed | None] = [None] * n
    for i in order:
        x, w = float(anchors[i]), float(widths[i])
        left = x if x + w <= hi else max(x - w, 0.0)
        right = left + w
        row, fallback = 0, None
        while row <= n:
            clash = leader_clash = False
            for j, (lj, rj, r) in spans.items():
                xj = float(anchors[j])
                if r == row and left < rj + pad and lj < right + pad:
                    clash = True  # two labels of one row
                elif r > row and left - pad < xj < right + pad:
                    clash = True  # a higher label's leader through this one
                elif r < row and lj - pad < x < rj + pad:
                    leader_clash = True  # this leader through a lower label
            if not clash and fallback is None:
                fallback = row
            if not clash and not leader_clash:
                break
            row += 1
        else:
            # only a label flipped at the right end can cover a leader in
            # every row: the leader then runs behind it (labels are opaque)
            row = fallback if fallback is not None else n + 1
        spans[i] = (left, right, row)
        out[i] = Placed(left, row)
    return [p for p in out if p is not None]


def envelope(t: np.ndarray, y: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of *y* per time bin, in order: what a line of *bins* pixels shows.

    A trace of 18 000 periods drawn 700 px wide puts ~25 samples on each
    pixel column; drawing the min and the max of each column draws the same
    picture (noise bands, spikes) for a fraction of the cost.

    Parameters
    ----------
    t, y : numpy.ndarray
        Samples, equally long.
    bins : int
        Number of bins (about the pixel width of the axes).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Times and values, two per bin (NaN where a bin has only NaN), or the
        input itself when it is no longer than ``4 * bins``.
    """
    n = len(t)
    if n <= 4 * bins or bins < 1:
        return t, y
    size = math.ceil(n / bins)
    m = math.ceil(n / size)
    pad = m * size - n
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(m, size)
    tt = np.concatenate([t, np.full(pad, t[-1])]).reshape(m, size)
    # fmin/fmax skip NaN (unfilled rows) unless the whole bin is NaN
    lo = np.fmin.reduce(yy, axis=1)
    hi = np.fmax.reduce(yy, axis=1)
    t_out = np.column_stack([tt[:, 0], tt[:, -1]]).reshape(-1)
    y_out = np.column_stack([lo, hi]).reshape(-1)
    return t_out, y_out


@dataclass
class EventFigure:
    """A figure of time panels under a label band, and optional zoom panels.

    Attributes
    ----------
    fig : matplotlib.figure.Figure
    panels : list[matplotlib.axes.Axes]
        The panels sharing the time axis, top to bottom.
    zooms : list[matplotlib.axes.Axes]
        The zoom panels, left to right (empty without zooms).
    labels : list[matplotlib.text.Text]
        The event labels (gid :data:`LABEL_GID`).
    panel_width_px : int
        Width of the time panels, px (the bins of :func:`envelope`).
    """

    fig: object
    panels: list
    zooms: list
    labels: list
    panel_width_px: int


def event_figure(
    title: str,
    xlim: tuple[float, float],
    marks: Sequence[Mark],
    panel_heights_in: Sequence[float],
    zoom_count: int = 0,
) -> EventFigure:
    """Build a figure: title, label band, panels sharing the time axis, zoom row.

    Parameters
    ----------
    title : str
        Figure title.
    xlim : (float, float)
        Time span of the panels, s (fixed: the label layout depends on it).
    marks : Sequence[Mark]
        Times to label; those outside *xlim* are left out, those closer than
        :data:`MERGE_PX` on the axis share one label.
    panel_heights_in : Sequence[float]
        Height of each time panel, in, top to bottom.
    zoom_count : int
        Number of zoom panels in a row under the time panels (0: none).

    Returns
    -------
    EventFigure
        With every mark's line drawn across the panels and its label placed.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    x0, x1 = float(xlim[0]), float(xlim[1])
    if not x1 > x0:
        x1 = x0 + 1.0
    fig = Figure(figsize=(FIG_WIDTH_IN, 4.0), dpi=DPI)
    renderer = FigureCanvasAgg(fig).get_renderer()
    width_px = FIG_WIDTH_IN * DPI
    ax_left_px, ax_w_px = LEFT_IN * DPI, (FIG_WIDTH_IN - LEFT_IN - RIGHT_IN) * DPI

    def to_px(t: float) -> float:
        return ax_left_px + (t - x0) / (x1 - x0) * ax_w_px

    # marks at (nearly) the same pixel become one label, in time order
    groups: list[tuple[float, list[Mark]]] = []
    for m in sorted((m for m in marks if x0 <= m.t <= x1), key=lambda m: m.t):
        x = to_px(m.t)
        if groups and x - groups[-1][0] < MERGE_PX:
            if m.label not in [g.label for g in groups[-1][1]]:
                groups[-1][1].append(m)
        else:
            groups.append((x, [m]))
    texts, widths, heights = [], [], []
    for _, ms in groups:
        txt = fig.text(0.0, 0.0, " / ".join(m.label for m in ms), fontsize=LABEL_FONT,
                       color=ms[0].color, ha="left", va="bottom", gid=LABEL_GID, zorder=3,
                       # opaque: a leader behind a label (see stack_labels) stays hidden
                       bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none"})
        bb = txt.get_window_extent(renderer)
        texts.append(txt)
        widths.append(bb.width)
        heights.append(bb.height)
    placed = stack_labels([g[0] for g in groups], widths, hi=width_px - 3.0)
    rows = 1 + max((p.row for p in placed), default=-1)
    row_px = (max(heights) if heights else 0.0) + 2.0
    band_in = (rows * row_px + (4.0 if rows else 0.0)) / DPI

    panels_in = sum(panel_heights_in) + STACK_GAP_IN * (len(panel_heights_in) - 1)
    zoom_in = (ZOOM_GAP_IN + ZOOM_IN) if zoom_count else 0.0
    height_in = TITLE_IN + band_in + panels_in + XLABEL_IN + zoom_in
    fig.set_size_inches(FIG_WIDTH_IN, height_in)
    H = height_in * DPI

    def fy(inch_from_top: float) -> float:
        return 1.0 - inch_from_top / height_in

    fig.suptitle(title, x=LEFT_IN / FIG_WIDTH_IN, y=fy(0.05), ha="left", va="top", fontsize=11)
    top_in = TITLE_IN + band_in
    axes_top_px = fy(top_in) * H
    panels = []
    y_in = top_in
    for k, h in enumerate(panel_heights_in):
        rect = [LEFT_IN / FIG_WIDTH_IN, fy(y_in + h), ax_w_px / width_px, h / height_in]
        ax = fig.add_axes(rect, sharex=panels[0] if panels else None)
        ax.set_xlim(x0, x1)
        ax.grid(True, linewidth=0.3)
        if k < len(panel_heights_in) - 1:
            ax.tick_params(labelbottom=False)
        panels.append(ax)
        y_in += h + STACK_GAP_IN
    panels[-1].set_xlabel("t (s)")

    for (x, ms), txt, p in zip(groups, texts, placed):
        y_px = axes_top_px + 3.0 + p.row * row_px
        txt.set_position((p.left / width_px, y_px / H))
        # the leader: from the plot's top edge up to the label's row
        fig.add_artist(Line2D([x / width_px] * 2, [axes_top_px / H, (y_px + 0.5 * heights[0]) / H],
                              transform=fig.transFigure, color=ms[0].color, linewidth=0.6,
                              linestyle=":"))
        for ax in panels:
            for m in ms:
                ax.axvline(m.t, color=m.color, linestyle="--", linewidth=0.7, zorder=1)

    zooms = []
    if zoom_count:
        zl, zr = LEFT_IN, 0.25
        zw = (FIG_WIDTH_IN - zl - zr - ZOOM_HGAP_IN * (zoom_count - 1)) / zoom_count
        zb = fy(height_in - 0.42)
        for k in range(zoom_count):
            rect = [(zl + k * (zw + ZOOM_HGAP_IN)) / FIG_WIDTH_IN, zb, zw / FIG_WIDTH_IN,
                    (ZOOM_IN - 0.42 - 0.25) / height_in]
            ax = fig.add_axes(rect)
            ax.grid(True, linewidth=0.3)
            ax.tick_params(labelsize=7)
            zooms.append(ax)
    return EventFigure(fig, panels, zooms, texts, int(ax_w_px))


def legend_outside(ax, fontsize: float = 8.0) -> None:
    """Legend in the right margin beside *ax*: it never covers the data."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  fontsize=fontsize, frameon=False, borderaxespad=0.0)


def zoom_window(t: np.ndarray, t_ev: float) -> np.ndarray:
    """Boolean mask of the zoom window around *t_ev* (s), inside the trace."""
    return (t >= t_ev - ZOOM_BEFORE_S) & (t <= t_ev + ZOOM_AFTER_S)


def set_ylim_from(ax, arrays: Sequence[np.ndarray], margin: float = 0.08) -> None:
    """Y limits of *ax* from the finite values of *arrays*, with a relative margin."""
    vals = [a[np.isfinite(a)] for a in arrays]
    vals = [v for v in vals if len(v)]
    if not vals:
        return
    lo = min(float(v.min()) for v in vals)
    hi = max(float(v.max()) for v in vals)
    span = hi - lo
    if span <= 0.0:
        span = max(abs(hi), 1.0) * 0.1
    ax.set_ylim(lo - margin * span, hi + margin * span)
