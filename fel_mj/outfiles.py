"""The one rule of every file a command writes where the user names it: checked up front, never overwritten.

Every ``fel-mj`` command checks each output path it was given before it computes anything:
the folder exists and takes a file, the path is not a folder (a figure option given an
existing folder writes its default name inside it), and the file is not there yet, unless
``--overwrite`` was given. Files are then written atomically (a temporary file in the same
folder, renamed over the target), so a replaced file is either the old one or the whole new one.
Run folders are always new (:func:`fel_mj.runs.make_run_dir`) and never need the option.
"""

from __future__ import annotations

import io
import os
import pathlib
import stat
import tempfile

from fel_mj.errors import ConfigError

__all__ = ["check_output_file", "save_figure", "figure_formats"]


def figure_formats() -> tuple[str, ...]:
    """The file types matplotlib writes (``png``, ``pdf``, ``svg``, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(sorted(FigureCanvasBase.get_supported_filetypes()))


def check_output_file(path, option: str, *, overwrite: bool = False, default_name: str | None = None,
                      figure: bool = False) -> pathlib.Path:
    """The path a command will write ``option`` to, checked before any computation.

    Parameters
    ----------
    path : path-like
    option : str
        The option's name in the message (``"--figure"``).
    overwrite : bool
        Accept an existing regular file (it is replaced atomically at the end).
    default_name : str, optional
        With it, an existing folder means ``folder/default_name``; without it a folder is refused.
    figure : bool
        The file is a matplotlib figure: its extension must be a format matplotlib writes.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ConfigError
        One line: an empty path, a folder, a missing or unwritable folder, an existing file
        (without ``overwrite``), something that is not a regular file (with it), an unknown figure format.
    """
    text = os.fspath(path)
    if not text:
        raise ConfigError(f"{option} needs a file path, got an empty string")
    p = pathlib.Path(text).expanduser()
    if p.is_dir():
        if default_name is None:
            raise ConfigError(f"{option} {p} is a folder; give a file path such as {p / 'out'}")
        p = p / default_name
    if figure:
        fmt = p.suffix[1:].lower()
        formats = figure_formats()
        if fmt not in formats:
            raise ConfigError(f"{option} {p}: the file name must end in a figure format "
                              f"({', '.join('.' + f for f in formats)}), e.g. .png")
    parent = p.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {p}: the folder {parent} does not exist; create it or choose another path")
    try:  # os.access says yes to root everywhere, even on a read-only mount: make and remove a probe
        fd, probe = tempfile.mkstemp(prefix=".fel_mj-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"{option} {p}: the folder {parent} is not writable ({exc.strerror or exc}); "
                          f"choose another path") from None
    if os.path.lexists(p):
        if not overwrite:
            raise ConfigError(f"{option} {p} exists: choose another file, or give --overwrite to replace it")
        mode = os.lstat(p).st_mode
        if not stat.S_ISREG(mode):
            raise ConfigError(f"{option} {p} exists and is not a regular file: it is never replaced, "
                              f"even with --overwrite")
    return p


def save_figure(fig, path, *, dpi: float | None = None) -> pathlib.Path:
    """Save a matplotlib figure atomically (the format from the extension): whole or not at all."""
    from fel_mj._io import write_bytes_atomic

    p = pathlib.Path(path)
    buf = io.BytesIO()
    kw = {} if dpi is None else {"dpi": dpi}
    fig.savefig(buf, format=p.suffix[1:].lower() or "png", **kw)
    return write_bytes_atomic(p, buf.getvalue())
