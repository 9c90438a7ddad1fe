"""A layout check for every figure the project draws (issue 28 section 2): no text leaves its
canvas, no two labels overlap.

:func:`layout_problems` draws the figure and compares the window extents (pixels) of its
visible texts: titles, axis labels, the tick labels that are drawn (inside the view
interval), legend entries and free texts. :func:`checked_savefig` is a fixture-ready patch
of ``Figure.savefig`` that records the problems of every figure saved in a test.
"""
from __future__ import annotations

import itertools

from matplotlib.figure import Figure
from matplotlib.text import Text

TOLERANCE_PX = 1.0


def _drawn_tick_labels(ax) -> list[Text]:
    """The tick labels matplotlib draws: those of ticks inside the axes (in pixels)."""
    out = []
    for axis, index in ((ax.xaxis, 0), (ax.yaxis, 1)):
        for tick in axis.get_major_ticks() + axis.get_minor_ticks():
            loc = tick.get_loc()
            point = (loc, 1.0) if index == 0 else (1.0, loc)
            frac = ax.transAxes.inverted().transform(ax.transData.transform(point))[index]
            if -1e-6 <= frac <= 1 + 1e-6:  # a tick at <= 0 on a log axis gives NaN: left out
                out += [lb for lb in (tick.label1, tick.label2)
                        if lb.get_visible() and lb.get_text().strip()]
    return out


def _texts(fig: Figure) -> list[Text]:
    texts: list[Text] = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        texts += _drawn_tick_labels(ax)
        texts += [t for t in (ax.title, ax._left_title, ax._right_title,  # noqa: SLF001
                              ax.xaxis.label, ax.yaxis.label) if t.get_text().strip()]
        texts += [t for t in ax.texts if t.get_visible() and t.get_text().strip()]
        legend = ax.get_legend()
        if legend is not None and legend.get_visible():
            texts += [t for t in legend.get_texts() if t.get_text().strip()]
            if legend.get_title().get_text().strip():
                texts.append(legend.get_title())
    texts += [t for t in fig.texts if t.get_visible() and t.get_text().strip()]
    if fig._suptitle is not None and fig._suptitle.get_text().strip():  # noqa: SLF001
        texts.append(fig._suptitle)  # noqa: SLF001
    unique = {id(t): t for t in texts}  # the suptitle is one of fig.texts too
    return list(unique.values())


def layout_problems(fig: Figure) -> list[str]:
    """Sentences naming each text that leaves the canvas or overlaps another (empty: fine)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    boxes = [(t, t.get_window_extent(renderer)) for t in _texts(fig)]
    problems = []
    for t, bb in boxes:
        if (bb.x0 < -TOLERANCE_PX or bb.y0 < -TOLERANCE_PX or bb.x1 > width + TOLERANCE_PX
                or bb.y1 > height + TOLERANCE_PX):
            problems.append(f'{t.get_text()!r} leaves the canvas ({bb.x0:.0f}..{bb.x1:.0f} x '
                            f'{bb.y0:.0f}..{bb.y1:.0f} px of {width:.0f} x {height:.0f})')
    for (t1, b1), (t2, b2) in itertools.combinations(boxes, 2):
        if t1 is t2:
            continue
        dx = min(b1.x1, b2.x1) - max(b1.x0, b2.x0)
        dy = min(b1.y1, b2.y1) - max(b1.y0, b2.y0)
        if dx > TOLERANCE_PX and dy > TOLERANCE_PX:
            problems.append(f'{t1.get_text()!r} overlaps {t2.get_text()!r}')
    return problems


class SavedFigures:
    """Every figure saved while installed: {file name: layout problems}."""

    def __init__(self) -> None:
        self.problems: dict[str, list[str]] = {}
        self._orig = Figure.savefig

    def install(self, monkeypatch) -> 'SavedFigures':
        orig = self._orig

        def savefig(fig, fname, *args, **kwargs):
            name = getattr(fname, 'name', None) or str(fname)
            self.problems[str(name).rsplit('/', 1)[-1]] = layout_problems(fig)
            return orig(fig, fname, *args, **kwargs)
        monkeypatch.setattr(Figure, 'savefig', savefig)
        return self

    def bad(self) -> dict[str, list[str]]:
        return {k: v for k, v in self.problems.items() if v}

