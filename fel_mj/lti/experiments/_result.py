"""The shape every paper reproduction returns: claim rows and a figure.

``result.name``, ``result.title``, ``result.rows`` (a list of :class:`ClaimRow`),
``result.plot(path)`` (a PNG, written atomically), ``result.ok`` (every row passed).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from fel_mj.errors import ConfigError

__all__ = ["ClaimRow", "ExperimentResult", "save_figure", "envelope", "new_figure", "lean"]

#: Resolution of the reproductions' PNGs [dots per inch].
DPI = 90


@dataclass(frozen=True)
class ClaimRow:
    """One claim of a paper, the paper's value, ours, and whether they agree.

    ``finding`` is set on a row whose claim we found not to hold as the paper states it,
    with the reason (e.g. a premise that no gain can satisfy). Such a row still shows
    ``ok=False`` (the measurement decides ``ok``, never the note); ``scripts/reproduce.py``
    reports it as a documented finding rather than as a failed reproduction. A row that
    disagrees without a finding is a failure.
    """

    claim: str
    paper: str
    measured: str
    ok: bool
    finding: str = ""

    @property
    def status(self) -> str:
        """``"yes"``, ``"NO (finding)"`` for a documented disagreement, or ``"NO"``."""
        if self.ok:
            return "yes"
        return "NO (finding)" if self.finding else "NO"

    @property
    def failed(self) -> bool:
        """A disagreement nobody explained: the reproduction itself failed."""
        return not self.ok and not self.finding

    def __post_init__(self):
        for name in ("claim", "paper", "measured", "finding"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(f"ClaimRow.{name} must be a string")
        object.__setattr__(self, "ok", bool(self.ok))


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    """Base of the reproduction results: subclasses implement :meth:`_draw` (a matplotlib Figure)."""

    name: str
    title: str
    rows: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Every claim agrees with the paper."""
        return all(r.ok for r in self.rows)

    @property
    def reproduced(self) -> bool:
        """No row failed: every claim agrees, or disagrees with a documented finding."""
        return not any(r.failed for r in self.rows)

    def table(self) -> str:
        """The rows as a plain-text table."""
        w = [max(len(h), *(len(getattr(r, a)) for r in self.rows)) if self.rows else len(h)
             for h, a in (("claim", "claim"), ("paper", "paper"), ("measured", "measured"))]
        line = f"{'claim':<{w[0]}} | {'paper':<{w[1]}} | {'measured':<{w[2]}} | ok"
        out = [self.title, line, "-" * len(line)]
        for r in self.rows:
            out.append(f"{r.claim:<{w[0]}} | {r.paper:<{w[1]}} | {r.measured:<{w[2]}} | {r.status}")
        for r in self.rows:
            if not r.ok and r.finding:
                out.append(f"  finding: {r.claim}: {r.finding}")
        return "\n".join(out)

    def _draw(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def plot(self, path) -> None:
        """Save the figure as a PNG at ``path`` (atomically: temp file, then os.replace)."""
        fig = self._draw()
        save_figure(fig, path)


def new_figure(nrows: int, ncols: int, figsize, **subplots):
    """A matplotlib Figure and its axes, without pyplot (no global state, ~0.1 s less to import).

    Returns ``(fig, axes)`` as :meth:`matplotlib.figure.Figure.subplots` gives them.
    """
    import matplotlib
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    # titles at a fixed height (axes.titley = 1): matplotlib otherwise places each title above the
    # tight bounding box of its axis at every draw, a third of the figures' drawing time
    with matplotlib.rc_context({"axes.titley": 1.0}):
        return fig, fig.subplots(nrows, ncols, **subplots)


def lean(*axes) -> None:
    """Fewer ticks on these axes: no minor ticks on a log axis, at most about five major ones on a
    linear axis. Ticks are most of matplotlib's drawing time (a tick is a handful of artists, each
    reading the rc parameters), and the figures read the same with fewer."""
    from matplotlib.ticker import MaxNLocator, NullLocator

    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                axis.set_minor_locator(NullLocator())
            elif axis.get_scale() == "linear":
                axis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))


def save_figure(fig, path) -> None:
    """Write a matplotlib figure to ``path`` as PNG, atomically (fel_mj._io); closes it if pyplot holds it."""
    import io
    import sys

    from fel_mj._io import write_bytes_atomic

    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    try:
        if not os.path.isdir(d):
            raise ConfigError(f"cannot write {path}: folder {d} does not exist")
        buf = io.BytesIO()
        lean(*fig.axes)
        fig.savefig(buf, format="png", dpi=DPI)
        write_bytes_atomic(path, buf.getvalue())
    finally:
        if "matplotlib.pyplot" in sys.modules:
            sys.modules["matplotlib.pyplot"].close(fig)


def envelope(t, y, buckets: int = 2000):
    """A long trace reduced for drawing: per bucket of samples its min and its max, in time order.

    A figure 1000-2000 pixels wide shows no more; spikes survive (unlike striding), and Agg draws
    4000 points instead of 10^5. Traces of at most 2 ``buckets`` samples are returned as they are.

    Parameters
    ----------
    t, y : (N,) array_like  times [s] and values
    buckets : int  number of buckets

    Returns
    -------
    (t', y') : (M,) ndarrays, M <= 2 buckets (+ 2)
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = t.size
    if n <= 2 * buckets:
        return t, y
    edges = np.linspace(0, n, buckets + 1).astype(int)
    idx = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        i, j = a + int(np.argmin(seg)), a + int(np.argmax(seg))
        idx.extend((i, j) if i <= j else (j, i))
    idx = np.unique(np.concatenate([[0], idx, [n - 1]]))
    return t[idx], y[idx]
