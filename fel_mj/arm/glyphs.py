"""One-stroke characters for the arm to write, from A. V. Hershey's single-stroke fonts.

Glyph outlines come from the ``HersheyFonts`` package (PyPI ``Hershey-Fonts``,
MIT-licensed code). **Font data credit: A. V. Hershey, U.S. National Bureau of
Standards** (the Hershey fonts, 1967), as the font data asks.

What this module does to a glyph:

1. Takes its strokes from the font (default ``"futural"``, a single-line sans
   serif), flips y up and scales it so the cap height (the digits' height) is
   1; x starts at the glyph's left edge, y = 0 is the baseline.
2. Joins the strokes into **one continuous path**. It tries every order and
   direction of the strokes (greedy beyond 5 strokes) and keeps the one with
   the shortest total pen-up travel. Where two strokes share an endpoint the
   join costs nothing: the futural ``4`` and ``7`` have two strokes each but
   become one path with no connector (``4``: up the stem, down the diagonal,
   along the bar; ``7``: along the top, down the diagonal). Any remaining
   pen-up move becomes a **drawn straight connector**; its length is reported
   in :attr:`GlyphPath.connector_lengths` and in the Reference ``meta``.
3. :class:`SmoothPath` resamples the joined polyline by arc length and smooths
   it with a Gaussian of width ``smoothing`` (in cap heights; periodic for a
   closed glyph such as ``0`` and ``8``, odd-reflected about the endpoints of
   an open one so the ends stay put), then fits a cubic spline: the result is
   C2 in arc length and keeps corners recognisable (rounded to a radius of
   about ``smoothing``).

In futural, the digits ``0 1 2 3 5 6 8 9`` are single strokes, ``4`` and ``7``
two strokes joined without a connector; see :func:`stroke_table` for every
supported character.
"""

from __future__ import annotations

import functools
import itertools
import string
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

from fel_mj.errors import ReferenceError_

__all__ = [
    "FONT",
    "SMOOTHING",
    "GlyphPath",
    "SmoothPath",
    "glyph_path",
    "supported_characters",
    "stroke_table",
]

#: The default Hershey font: futural (single-stroke sans serif).
FONT: str = "futural"
#: Default Gaussian smoothing width of a glyph path [cap heights].
SMOOTHING: float = 0.03

_CANDIDATES = string.digits + string.ascii_uppercase + string.ascii_lowercase
_MAX_EXHAUSTIVE = 5  # strokes; 5! * 2^5 = 3840 orderings


@functools.lru_cache(maxsize=8)
def _font(name: str):
    from HersheyFonts import HersheyFonts

    f = HersheyFonts()
    if name not in f.default_font_names:
        raise ReferenceError_(f"unknown Hershey font {name!r}; available: {', '.join(f.default_font_names)}")
    f.load_default_font(name)
    return f


def _raw_strokes(char: str, font: str) -> list[np.ndarray]:
    """The font's strokes of one character, in font units (y down)."""
    f = _font(font)
    strokes = []
    for s in f.strokes_for_text(char):
        a = np.asarray(s, dtype=float)
        if a.ndim == 2 and len(a) >= 2:
            keep = np.r_[True, np.any(np.diff(a, axis=0) != 0, axis=1)]  # drop repeated vertices
            a = a[keep]
            if len(a) >= 2:
                strokes.append(a)
    return strokes


@functools.lru_cache(maxsize=8)
def supported_characters(font: str = FONT) -> str:
    """The characters :func:`glyph_path` can draw: digits 0-9, then the letters the font has.

    Returns
    -------
    str
        e.g. ``"0123456789ABC...xyz"``.
    """
    return "".join(c for c in _CANDIDATES if _raw_strokes(c, font))


@dataclass(frozen=True)
class GlyphPath:
    """One character as one continuous polyline.

    Attributes
    ----------
    char : str
    font : str
    points : (K, 2) ndarray
        Vertices (x, y) in cap heights, y up, y = 0 the baseline, x = 0 the glyph's left edge.
    closed : bool
        True when the path ends where it starts (``0``, ``8``).
    n_strokes : int
        Strokes in the font (1 = a true single-stroke glyph).
    connector_lengths : tuple of float
        Lengths of the drawn straight pen-up connectors [cap heights]; empty
        when every join was at a shared endpoint.
    """

    char: str
    font: str
    points: np.ndarray
    closed: bool
    n_strokes: int
    connector_lengths: tuple[float, ...]

    @property
    def single_stroke(self) -> bool:
        """True when the font draws the glyph in one stroke."""
        return self.n_strokes == 1

    @property
    def length(self) -> float:
        """Polyline length [cap heights], connectors included."""
        return float(np.sum(np.hypot(*np.diff(self.points, axis=0).T)))

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [cap heights]."""
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _check_char(char: Any, font: str) -> str:
    """The one checker for a character to write."""
    supported = supported_characters(font)
    if not isinstance(char, str) or len(char) != 1 or char not in supported:
        raise ReferenceError_(f"unknown character {char!r}: supported are {supported}")
    return char


def _join(strokes: list[np.ndarray]) -> tuple[np.ndarray, tuple[float, ...]]:
    """Order and orient strokes to minimise pen-up travel; return one polyline and the connectors."""
    n = len(strokes)
    if n == 1:
        return strokes[0], ()

    def cost(seq):
        return sum(float(np.hypot(*(b[0] - a[-1]))) for a, b in zip(seq, seq[1:]))

    best, best_cost = None, np.inf
    if n <= _MAX_EXHAUSTIVE:
        for order in itertools.permutations(range(n)):
            for flips in itertools.product((False, True), repeat=n):
                seq = [strokes[i][::-1] if f else strokes[i] for i, f in zip(order, flips)]
                c = cost(seq)
                if c < best_cost - 1e-12:
                    best, best_cost = seq, c
    else:  # greedy nearest endpoint from every start
        for start in range(n):
            for flip0 in (False, True):
                left = set(range(n)) - {start}
                seq = [strokes[start][::-1] if flip0 else strokes[start]]
                while left:
                    end = seq[-1][-1]
                    i, f = min(((i, f) for i in left for f in (False, True)),
                               key=lambda it: np.hypot(*((strokes[it[0]][-1] if it[1] else strokes[it[0]][0]) - end)))
                    seq.append(strokes[i][::-1] if f else strokes[i])
                    left.remove(i)
                c = cost(seq)
                if c < best_cost - 1e-12:
                    best, best_cost = seq, c
    pts = [best[0]]
    connectors = []
    for a, b in zip(best, best[1:]):
        gap = float(np.hypot(*(b[0] - a[-1])))
        if gap < 1e-9:
            pts.append(b[1:])
        else:
            connectors.append(gap)
            pts.append(b)
    return np.vstack(pts), tuple(connectors)


@functools.lru_cache(maxsize=256)
def _glyph_path_cached(char: str, font: str) -> GlyphPath:
    f = _font(font)
    opts = f.render_options
    cap, base = float(opts.cap_line), float(opts.base_line)
    height = base - cap  # font units from cap line down to the baseline (y down)
    raw = _raw_strokes(char, font)
    pts, connectors = _join(raw)
    xy = np.column_stack([pts[:, 0], base - pts[:, 1]]) / height  # y up, baseline at 0
    xy[:, 0] -= xy[:, 0].min()
    xy.setflags(write=False)
    closed = bool(np.allclose(xy[0], xy[-1], atol=1e-12))
    return GlyphPath(char=char, font=font, points=xy, closed=closed, n_strokes=len(raw),
                     connector_lengths=tuple(c / height for c in connectors))


def glyph_path(char: str, font: str = FONT) -> GlyphPath:
    """One character as one continuous polyline in cap heights.

    Parameters
    ----------
    char : str
        One of :func:`supported_characters`.
    font : str, optional
        A Hershey font name of the ``HersheyFonts`` package (default ``"futural"``).

    Raises
    ------
    ReferenceError_
        An unknown character (the message lists the supported ones) or font.
    """
    if not isinstance(font, str):
        raise ReferenceError_(f"font must be a Hershey font name, got {font!r}")
    _font(font)
    return _glyph_path_cached(_check_char(char, font), font)


def stroke_table(font: str = FONT) -> dict[str, dict[str, Any]]:
    """For every supported character: font strokes, connectors and their length.

    Returns
    -------
    dict
        ``{char: {"strokes": int, "connectors": int, "connector_length": float,
        "closed": bool}}`` with lengths in cap heights.
    """
    out = {}
    for c in supported_characters(font):
        g = glyph_path(c, font)
        out[c] = {"strokes": g.n_strokes, "connectors": len(g.connector_lengths),
                  "connector_length": float(sum(g.connector_lengths)), "closed": g.closed}
    return out


class SmoothPath:
    """A polyline resampled by arc length, Gaussian-smoothed, and fitted with a C2 cubic spline.

    The parameter ``s`` is the arc length of the *unsmoothed* polyline, so the
    path is smooth in ``s`` even through cusps and sharp corners (where
    ``|P'(s)| < 1``: the smoothed path is shorter there).

    .. math:: P(s) = (g_\\sigma * \\Pi)(s), \\quad
              g_\\sigma(s) = \\frac{e^{-s^2 / 2\\sigma^2}}{\\sqrt{2\\pi}\\,\\sigma}

    with ``Pi`` the polyline by arc length (extended periodically when closed,
    by odd reflection ``Pi(-s) = 2 Pi(0) - Pi(s)`` about each end when open, so
    the ends are fixed and ``P''`` vanishes there), sampled every ``sigma/10``
    and interpolated by a cubic spline (periodic when closed, natural when open).

    Parameters
    ----------
    points : (K, 2) array_like
        Polyline vertices (any length unit).
    sigma : float
        Smoothing width, in the units of ``points`` (> 0).
    closed : bool, optional
        Treat the path as closed (default: when its ends coincide).

    Attributes
    ----------
    length : float
        Arc length of the unsmoothed polyline (the domain of ``s`` is [0, length]).
    """

    def __init__(self, points: Any, sigma: float, closed: bool | None = None) -> None:
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 2 or len(P) < 2 or not np.all(np.isfinite(P)):
            raise ReferenceError_(f"a path needs at least 2 finite (x, y) points, got shape {P.shape}")
        seg = np.hypot(*np.diff(P, axis=0).T)
        keep = np.r_[True, seg > 0]
        P, seg = P[keep], seg[seg > 0]
        if len(P) < 2:
            raise ReferenceError_("a path needs at least two distinct points")
        sigma = float(sigma)
        if not (np.isfinite(sigma) and sigma > 0):
            raise ReferenceError_(f"smoothing must be positive, got {sigma!r}")
        s_knots = np.r_[0.0, np.cumsum(seg)]
        L = float(s_knots[-1])
        if closed is None:
            closed = bool(np.allclose(P[0], P[-1], atol=1e-9 * max(1.0, L)))
        self.length = L
        self.closed = bool(closed)
        self.sigma = sigma
        m = max(int(np.ceil(L / (sigma / 10.0))), 200)
        if self.closed:
            s = np.linspace(0.0, L, m + 1)
            xy = np.column_stack([np.interp(s[:-1], s_knots, P[:, k]) for k in (0, 1)])
            sm = gaussian_filter1d(xy, sigma / (L / m), axis=0, mode="wrap", truncate=5.0)
            sm = np.vstack([sm, sm[:1]])
            self._spline = CubicSpline(s, sm, bc_type="periodic")
        else:
            h = L / m
            s = np.linspace(0.0, L, m + 1)
            xy = np.column_stack([np.interp(s, s_knots, P[:, k]) for k in (0, 1)])
            pad = min(int(np.ceil(6 * sigma / h)), m)
            head = 2 * xy[0] - xy[pad:0:-1]
            tail = 2 * xy[-1] - xy[-2:-pad - 2:-1]
            ext = np.vstack([head, xy, tail])
            sm = gaussian_filter1d(ext, sigma / h, axis=0, mode="nearest", truncate=5.0)[pad:pad + m + 1]
            sm[0], sm[-1] = xy[0], xy[-1]  # exact by odd symmetry; remove round-off
            self._spline = CubicSpline(s, sm, bc_type="natural")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)

    def __call__(self, s: Any, nu: int = 0) -> np.ndarray:
        """``P(s)`` (``nu = 0``) or its ``nu``-th derivative in ``s`` (0, 1, 2), shape ``s.shape + (2,)``."""
        return {0: self._spline, 1: self._d1, 2: self._d2}[nu](s)
