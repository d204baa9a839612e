"""Heatmaps of a sweep's table: where the learner is stable, and how accurate it is.

Two maps per pair of swept axes (one panel per controller / character / option value):

- **stability**: the share of the cell's arm-runs that are *stable*: not diverged
  (no :class:`~fel_mj.errors.PhysicsError`, every metric finite) and the last trial's
  pen error no larger than the first's;
- **accuracy**: the median over the cell's non-diverged arm-runs of the last trial's
  pen error in % of PD (the RMS in mm when the sweep ran without baselines).

On an ``alpha x delay_ms`` map the delay rule ``alpha d = c``
(:data:`fel_mj.arm.learners.DELAY_ALPHA_PRODUCT`, the product
:func:`~fel_mj.arm.learners.delay_safe_alpha` keeps a default alpha below) is drawn
over the cells. Drawn with matplotlib's Agg canvas (no display, no global backend change).
"""

from __future__ import annotations

import io
import math
import pathlib
from typing import Any, Sequence

import numpy as np

from fel_mj._io import write_bytes_atomic
from fel_mj.arm.learners import DELAY_ALPHA_PRODUCT

__all__ = ["draw_maps", "map_pairs", "cell_values", "stable_mask", "map_figure", "map_columns"]

#: Preferred (x, y) pairs, drawn when both axes are swept.
PREFERRED: tuple[tuple[str, str], ...] = (("delay_ms", "alpha"), ("tool_mass", "alpha"),
                                          ("noise_std", "alpha"), ("mass_scale", "alpha"))
#: Axes that split a map into panels instead of being its x or y.
FACETS: tuple[str, ...] = ("controller", "character")


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def map_pairs(axes: dict[str, Sequence[Any]]) -> list[tuple[str, str | None]]:
    """The (x, y) axis pairs to draw: the preferred ones present, else the first two numeric swept axes.

    ``y`` is None for a grid with one numeric swept axis (a one-row map).
    """
    swept = [k for k, v in axes.items() if len(v) > 1 and _numeric(v) and k not in FACETS]
    pairs = [(x, y) for x, y in PREFERRED if x in swept and y in swept]
    if pairs:
        return pairs
    if len(swept) >= 2:
        return [(swept[1], swept[0])]
    if len(swept) == 1:
        return [(swept[0], None)]
    return []


def stable_mask(cols: dict[str, np.ndarray]) -> np.ndarray:
    """Per row: not diverged, finite, and the last trial's error <= the first's."""
    first, last = cols["rms_first_mm"], cols["rms_last_mm"]
    with np.errstate(invalid="ignore"):
        return (~cols["diverged"]) & np.isfinite(last) & (last <= first)


def cell_values(cols: dict[str, np.ndarray], rows: np.ndarray, x: str, y: str | None, xs, ys):
    """(stability share, accuracy median, count) arrays of shape (len(ys), len(xs)) over ``rows``."""
    stable = stable_mask(cols)
    have_pd = np.isfinite(cols["pct_of_pd_last"]).any()
    acc = cols["pct_of_pd_last"] if have_pd else cols["rms_last_mm"]
    S = np.full((len(ys), len(xs)), np.nan)
    A = np.full_like(S, np.nan)
    N = np.zeros(S.shape, dtype=int)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            sel = rows & (cols[x] == xv)
            if y is not None:
                sel &= cols[y] == yv
            n = int(sel.sum())
            N[j, i] = n
            if n:
                S[j, i] = float(stable[sel].mean())
                ok = sel & ~cols["diverged"] & np.isfinite(acc)
                if ok.any():
                    A[j, i] = float(np.median(acc[ok]))
    return S, A, N, ("last trial, % of PD" if have_pd else "last trial RMS [mm]")


def _short(v: float) -> str:
    """A cell's number in at most 4 characters: 0.93, 19.3, 106, 1e4; "div" when no run stayed finite."""
    if not np.isfinite(v):
        return "div"
    if v < 100:
        return f"{v:.3g}"
    if v < 1e4:
        return f"{v:.0f}"
    return f"{v:.0e}".replace("e+0", "e").replace("e+", "e")


def _delay_rule(ax, xs, ys) -> None:
    """alpha = c / d over an alpha (y, log-spaced index) x delay_ms (x) map of cells."""
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    if len(ys) < 2 or np.any(ys <= 0) or np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) <= 0):
        return
    d = np.linspace(max(xs[0], 1e-3), xs[-1], 200)  # [ms]
    a = DELAY_ALPHA_PRODUCT / (d * 1e-3)
    keep = (a >= ys[0]) & (a <= ys[-1])
    if not keep.any():
        return
    xi = np.interp(d[keep], xs, np.arange(len(xs)))
    yi = np.interp(np.log(a[keep]), np.log(ys), np.arange(len(ys)))
    ax.plot(xi, yi, color="white", lw=2.5)
    ax.plot(xi, yi, color="black", lw=1.2, ls="--", label=f"alpha d = {DELAY_ALPHA_PRODUCT:g}")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)


def map_columns(table, axes: dict[str, Sequence[Any]]) -> dict[str, np.ndarray]:
    """The table's columns as arrays for the maps (nulls as NaN), each grid axis as its grid values."""
    cols = {n: np.asarray(table.column(n).to_numpy(zero_copy_only=False)) for n in table.column_names
            if n != "rms_per_trial_mm"}
    cols["diverged"] = cols["diverged"].astype(bool)
    for k in ("rms_first_mm", "rms_last_mm", "pct_of_pd_last"):  # nulls (no trial, no baseline) as NaN
        cols[k] = np.array([np.nan if v is None else v for v in cols[k]], dtype=float)
    cols.update(_grid_columns(axes, cols["grid_index"]))
    return cols


def _grid_columns(axes: dict[str, Sequence[Any]], grid_index: np.ndarray) -> dict[str, np.ndarray]:
    """Each axis's grid value per row, from the rows' ``grid_index`` (mixed radix, last axis fastest): what a
    map selects by (a table column holds the resolved value, which for some fields is another thing)."""
    out: dict[str, np.ndarray] = {}
    rest = np.asarray(grid_index, dtype=np.int64)
    for field, vals in reversed(list(axes.items())):
        rest, i = np.divmod(rest, len(vals))
        arr = np.empty(len(i), dtype=object)
        arr[:] = [vals[j] for j in i]
        out[field] = arr
    return out


def _unit(table, field: str) -> str:
    """The unit of a grid field from the table's field metadata (a per-joint field: its shoulder column's)."""
    names = table.schema.names
    name = field if field in names else f"{field}_shoulder"
    if name not in names:
        return ""
    meta = table.schema.field(name).metadata or {}
    return meta.get(b"unit", b"").decode()


def _label(table, field: str) -> str:
    u = _unit(table, field)
    return f"{field} [{u}]" if u else field


def draw_maps(table, out_dir: str | pathlib.Path, axes: dict[str, Sequence[Any]],
              pairs: Sequence[tuple[str, str | None]] | None = None) -> list[pathlib.Path]:
    """Draw the stability and accuracy maps of a sweep's table into ``out_dir``.

    Axes carry their units (from the table's field metadata); the accuracy map's colour bar
    is in the cells' own unit (% of PD, on a log scale), the stability map's in the share
    of the cell's runs that stayed stable.

    Parameters
    ----------
    table : pyarrow.Table
        The sweep's rows.
    out_dir : path-like
    axes : mapping
        The grid's axes (field -> values), in order.
    pairs : sequence of (x, y), optional
        The maps' axes (default :func:`map_pairs`); the other numeric axes (seeds) are the
        cells' runs, a non-numeric one a panel.

    Returns
    -------
    list of pathlib.Path
        ``stability_<y>_x_<x>.png`` and ``accuracy_<y>_x_<x>.png`` per pair.
    """
    out_dir = pathlib.Path(out_dir)
    cols = map_columns(table, axes)
    facet_axes = [k for k in axes if len(axes[k]) > 1 and (k in FACETS or not _numeric(axes[k]))]
    facets: list[dict[str, Any]] = [{}]
    for k in facet_axes:
        facets = [{**f, k: v} for f in facets for v in axes[k]]
    paths = []
    for x, y in (pairs if pairs is not None else map_pairs({k: list(v) for k, v in axes.items()})):
        xs = sorted(axes[x])
        ys = sorted(axes[y]) if y is not None else [None]
        for kind in ("stability", "accuracy"):
            paths.append(_draw(table, cols, facets, kind, x, y, xs, ys, out_dir))
    return paths


def _draw(table, cols, facets, kind: str, x: str, y: str | None, xs, ys, out_dir: pathlib.Path) -> pathlib.Path:
    """One map (all its panels) as a PNG."""
    fig = map_figure(table, cols, facets, kind, x, y, xs, ys)
    path = out_dir / f"{kind}_{(y + '_x_') if y else ''}{x}.png"
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return write_bytes_atomic(path, buf.getvalue())


def map_figure(table, cols, facets, kind: str, x: str, y: str | None, xs, ys):
    """The matplotlib Figure of one map: a panel per facet, axes with units, a colour bar in the cells' units."""
    import matplotlib
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    n = len(facets)
    ncol = min(n, 3)
    nrow = math.ceil(n / ncol)
    fig = Figure(figsize=(4.6 * ncol + 0.6, 3.8 * nrow), dpi=110, layout="constrained")
    for k, facet in enumerate(facets):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        rows = np.ones(table.num_rows, dtype=bool)
        for fk, fv in facet.items():
            rows &= cols[fk] == fv
        S, A, N, acc_label = cell_values(cols, rows, x, y, xs, ys)
        if kind == "stability":
            M, norm, cmap, label = S, None, "RdYlGn", "share of the cell's runs that stayed stable"
        else:
            M = A
            finite = M[np.isfinite(M) & (M > 0)]
            lo = float(finite.min()) if finite.size else 1.0
            hi = float(finite.max()) if finite.size else 10.0
            norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10.0)
            cmap, label = "viridis_r", f"median, {acc_label}"
        cm = matplotlib.colormaps[cmap].with_extremes(bad="0.75")  # grey: no run stayed finite
        im = ax.imshow(np.ma.masked_invalid(M), origin="lower", aspect="auto", cmap=cm, norm=norm,
                       vmin=0.0 if norm is None else None, vmax=1.0 if norm is None else None,
                       interpolation="nearest")
        if M.size <= 400:
            for j in range(M.shape[0]):
                for i in range(M.shape[1]):
                    if N[j, i] == 0:
                        continue
                    text = f"{S[j, i]:.2f}" if kind == "stability" else _short(A[j, i])
                    dark = kind == "accuracy" and np.isfinite(M[j, i]) and norm(M[j, i]) > 0.6  # viridis_r: dark
                    ax.text(i, j, text, ha="center", va="center", fontsize=6, color="white" if dark else "black")
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
        ax.set_xlabel(_label(table, x))
        if y is not None:
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
            ax.set_ylabel(_label(table, y))
        else:
            ax.set_yticks([])
        if facet:  # a panel's title only names what tells it from the others
            ax.set_title(", ".join(f"{fk} {fv}" for fk, fv in facet.items()), fontsize=9)
        if (x, y) == ("delay_ms", "alpha"):
            _delay_rule(ax, xs, ys)
        cbar = fig.colorbar(im, ax=ax, label=label, shrink=0.85)
        if norm is not None:  # a log scale, its ticks written in the cells' own numbers (not 10^x)
            from matplotlib.ticker import FuncFormatter

            plain = FuncFormatter(lambda v, _: f"{v:.3g}")
            cbar.ax.yaxis.set_major_formatter(plain)
            cbar.ax.yaxis.set_minor_formatter(plain)
    fig.suptitle(f"{kind}: {_label(table, y) + ' x ' if y else ''}{_label(table, x)}", fontsize=10)
    return fig
