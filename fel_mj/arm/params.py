"""Learned-parameter files: save, load, validate.

The file is a NumPy ``.npz`` archive (readable with nothing but numpy):

=================  ==========================================================
entry              content
=================  ==========================================================
``__meta__``       a 0-d string array holding one JSON object (below)
``<name>``         each learned array of the controller, e.g. ``Theta`` (2, l)
                   for MIMO-FEL, ``theta`` (p,) for the regressor FEL
=================  ==========================================================

The JSON metadata::

    {"format": "fel_mj.params", "format_version": 1,
     "controller": "mimo-fel",            # the controller kind
     "structure": {...},                  # Controller.structure(): filter poly, nu,
                                          # prefilter, gains, regressor columns, ...
     "fel_mj_version": "0.1.0",
     "model_file": "twolink.xml", "model_sha256": "...",
     "trials_learned": 10, "task": "digit-8",
     "created_utc": "2026-12-12T09:00:00Z"}

Files are written atomically (a temporary file in the same folder, then
``os.replace``): a crash never leaves half a file under the final name.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import math
import os
import pathlib
import zipfile
from typing import Any, Mapping, Sequence

import numpy as np

from fel_mj._io import write_bytes_atomic
from fel_mj.errors import ParameterError

__all__ = ["FORMAT", "FORMAT_VERSION", "save_params", "read_params", "read_npz", "load_into", "file_sha256",
           "STRUCTURE_KEYS_FREE"]

FORMAT = "fel_mj.params"
FORMAT_VERSION = 1

#: Structure entries that may differ between the file and the controller that
#: loads it (they do not change what the parameters mean): the adaptation gain
#: and how it was chosen, the PD gains of K_fb, the known sensor delay, and the
#: MIMO-FEL preset's name (the layout entries it sets are compared one by one).
STRUCTURE_KEYS_FREE = frozenset({"alpha", "alpha_source", "kp", "kd", "sensor_delay", "variant", "class",
                                 "robust"})


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def save_params(path: str | os.PathLike[str], controller, *, model_path: str | os.PathLike[str] | None = None,
                trials_learned: int = 0, task: str | None = None) -> pathlib.Path:
    """Write a controller's learned parameters with their metadata, atomically.

    Parameters
    ----------
    path : path-like
        Destination (``.npz`` is appended if missing). Its folder must exist.
    controller : Learner
        A learning controller (one arm; its parameters must not be empty).
    model_path : path-like, optional
        The MJCF the parameters were learned on (its name and hash are stored).
    trials_learned : int
        Total trials these parameters have learned from (across continued runs).
    task : str, optional

    Returns
    -------
    pathlib.Path
        The file written.
    """
    from fel_mj import __version__

    params = controller.arm_params(0)
    if not params:
        raise ParameterError(f"{controller.name} has no learned parameters to save (it does not learn)")
    path = pathlib.Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    if not path.parent.is_dir():
        raise ParameterError(f"cannot save parameters: folder {path.parent} does not exist")
    if "__meta__" in params:
        raise ParameterError("a parameter may not be named '__meta__'")
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "controller": controller.name,
        "structure": controller.structure(),
        "fel_mj_version": __version__,
        "model_file": pathlib.Path(model_path).name if model_path else None,
        "model_sha256": file_sha256(model_path) if model_path else None,
        "trials_learned": int(trials_learned),
        "task": task,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "arrays": {k: list(np.shape(v)) for k, v in params.items()},
    }
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.array(json.dumps(meta, sort_keys=True)), **params)
    return write_bytes_atomic(path, buf.getvalue())


#: The most bytes a parameter file's arrays may take when the learner's shapes are not known (a log's
#: attachment); with them, the file may hold exactly those arrays and no more.
MAX_PARAMS_BYTES = 64 * 2 ** 20
#: The most bytes of the ``__meta__`` JSON.
MAX_META_BYTES = 2 ** 20
#: The most entries of an archive.
MAX_ENTRIES = 256

_ACCEPTED = "float or integer arrays"


def read_npz(source, *, what: str, expected: Mapping[str, Sequence[int]] | None = None, n_arms: int = 1,
             max_bytes: int = MAX_PARAMS_BYTES, meta: bool = False,
             only: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of a received ``.npz`` (a file or bytes), every header checked before any array is read.

    The archive's directory and each entry's ``.npy`` header (:func:`numpy.lib.format.read_magic`,
    ``read_array_header_*``) are read first: an entry must be an array of real numbers (float or
    integer: no strings, objects, booleans, records, and no complex numbers whose imaginary part
    would be dropped), of the expected shape (``expected[name]``, or with the arm axis
    ``(n_arms, *shape)``), and its uncompressed size must be what its header says. Only then are
    the arrays read, at most ``max_bytes`` in all (with ``expected``: exactly their size), so a
    small archive that inflates to gigabytes is refused by its headers. Pickles are never loaded.

    Parameters
    ----------
    source : path or bytes
    what : str
        The file as the messages name it.
    expected : mapping of str to shape, optional
        The learner's ``param_shapes()``; entries outside it are refused.
    meta : bool
        Expect a ``__meta__`` entry (a 0-d string array of at most :data:`MAX_META_BYTES`).
    only : sequence of str, optional
        Read only these entries (the others are neither checked nor read).

    Raises
    ------
    ParameterError
        One line: what is wrong and what is accepted.
    """
    from numpy.lib import format as npf

    try:
        zf = zipfile.ZipFile(io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else source)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError, NotImplementedError) as exc:
        raise ParameterError(f"{what} is not a fel_mj parameter file (.npz, a zip of .npy arrays): "
                             f"{type(exc).__name__}") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_ENTRIES:
            raise ParameterError(f"{what} has {len(infos)} entries; a parameter file has at most {MAX_ENTRIES}")
        plan, seen, total = [], set(), 0
        for info in infos:
            name = info.filename
            key = name[:-4] if name.endswith(".npy") else None
            if key is None or info.is_dir() or key in seen:
                raise ParameterError(f"{what}: entry {name!r} is not one .npy array; a parameter file holds "
                                     f"only NAME.npy arrays")
            seen.add(key)
            if only is not None and key not in only:
                continue
            is_meta = meta and key == "__meta__"
            if not is_meta and expected is not None and key not in expected:
                raise ParameterError(f"{what} holds {key!r}, which the learner has no parameter for "
                                     f"(it has {', '.join(expected) or 'none'})")
            try:
                with zf.open(info) as f:
                    version = npf.read_magic(f)
                    if version == (1, 0):
                        shape, fortran, dtype = npf.read_array_header_1_0(f)
                    elif version in ((2, 0), (3, 0)):
                        shape, fortran, dtype = npf.read_array_header_2_0(f)
                    else:
                        raise ValueError(f"npy format version {version}")
                    head = f.tell()
            except (ValueError, OSError, EOFError, SyntaxError, TypeError, zipfile.BadZipFile, NotImplementedError,
                    RuntimeError) as exc:
                raise ParameterError(f"{what}: entry {name!r} has no readable .npy header "
                                     f"({type(exc).__name__})") from None
            if is_meta:
                if dtype.kind != "U" or shape != ():
                    raise ParameterError(f"{what}: '__meta__' must be one string (a 0-d str array), got "
                                         f"{dtype} {shape}")
                limit = MAX_META_BYTES
            else:
                if dtype.hasobject or dtype.kind not in "fiu" or dtype.fields is not None or dtype.subdtype:
                    why = {"c": "complex: the imaginary part would be dropped", "U": "strings", "S": "bytes",
                           "O": "Python objects", "b": "booleans", "V": "records"}.get(dtype.kind, str(dtype))
                    raise ParameterError(f"{what}: parameter {key!r} holds {why} ({dtype}); parameters are "
                                         f"{_ACCEPTED}")
                if expected is not None:
                    want = tuple(int(d) for d in expected[key])
                    if tuple(shape) not in (want, (n_arms, *want)):
                        raise ParameterError(f"{what}: parameter {key!r} has shape {tuple(shape)}, the learner's is "
                                             f"{want}" + (f" (or {(n_arms, *want)})" if n_arms > 1 else ""))
                limit = max_bytes if expected is None else math.inf  # with shapes: exactly the learner's size
            nbytes = math.prod(shape) * dtype.itemsize
            if info.file_size != head + nbytes:
                raise ParameterError(f"{what}: entry {name!r} holds {info.file_size} bytes, its header says "
                                     f"{head + nbytes}: a damaged or crafted file")
            if not is_meta:
                total += nbytes
            if nbytes > limit or (expected is None and total > max_bytes):
                raise ParameterError(f"{what}: {'its __meta__' if is_meta else 'its arrays'} would take "
                                     f"{max(nbytes, total) / 2 ** 20:.1f} MB unpacked, "
                                     f"more than the {limit / 2 ** 20:g} MB a parameter file may hold")
            plan.append((key, info))
        out = {}
        for key, info in plan:
            try:
                with zf.open(info) as f:
                    out[key] = npf.read_array(f, allow_pickle=False)
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, RuntimeError) as exc:
                raise ParameterError(f"{what}: entry {info.filename!r} cannot be read ({type(exc).__name__}: "
                                     f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
            except Exception as exc:  # zlib.error and the like: a damaged entry
                raise ParameterError(f"{what}: entry {info.filename!r} is damaged ({type(exc).__name__})") from None
    return out


def read_params(path: str | os.PathLike[str], *, expected: Mapping[str, Sequence[int]] | None = None,
                n_arms: int = 1, meta_only: bool = False) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a parameter file written by :func:`save_params`, bounded (:func:`read_npz`).

    Parameters
    ----------
    path : path
    expected : mapping of str to shape, optional
        The loading learner's ``param_shapes()``: checked in the headers before any array is read.
    n_arms : int
        The loading learner's arms (an array may carry the arm axis).
    meta_only : bool
        Read the metadata alone (``params`` is then empty).

    Returns
    -------
    params : dict of str to ndarray
    meta : dict
        The JSON metadata.

    Raises
    ------
    ParameterError
        Missing file, not an npz, an entry that is not a real array of the expected shape, or one
        that would unpack past the bound; no or bad metadata, another format or version.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ParameterError(f"parameter file not found: {path}")
    arrays = read_npz(path, what=str(path), expected=expected, n_arms=n_arms, meta=True,
                      only=("__meta__",) if meta_only else None)
    if "__meta__" not in arrays:
        raise ParameterError(f"{path} has no '__meta__' entry: not a fel_mj parameter file")
    try:
        meta = json.loads(str(arrays.pop("__meta__")))
    except (json.JSONDecodeError, RecursionError):
        raise ParameterError(f"{path}: '__meta__' is not valid JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ParameterError(f"{path}: format must be {FORMAT!r}, got {meta.get('format') if isinstance(meta, dict) else meta!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ParameterError(f"{path}: format_version must be {FORMAT_VERSION}, got {meta.get('format_version')!r}")
    for key, kind, accepted in (("structure", dict, "a JSON object"), ("controller", str, "a string"),
                                ("trials_learned", int, "an integer >= 0"), ("model_sha256", str, "a string"),
                                ("model_file", str, "a string")):
        v = meta.get(key)
        if v is not None and (not isinstance(v, kind) or isinstance(v, bool)
                              or (kind is int and v < 0)):
            raise ParameterError(f"{path}: '__meta__' entry {key!r} must be {accepted}, got {v!r:.60}")
    return arrays, meta


def load_into(controller, path: str | os.PathLike[str], *,
              model_path: str | os.PathLike[str] | None = None) -> tuple[dict[str, Any], list[str]]:
    """Load a parameter file into a controller after checking that it fits.

    The controller kind and every structure entry (prefilter, filter
    polynomial, eta layout, regressor columns, ...) must match; the adaptation
    gain and the PD gains may differ (listed in the notes). A different model
    file is allowed (learning on one arm and continuing on another is an
    experiment) and is reported in the notes.

    Returns
    -------
    meta : dict
    notes : list of str
        Human-readable differences that were accepted.

    Raises
    ------
    ParameterError
        Naming the first mismatch.
    """
    _, meta = read_params(path, meta_only=True)  # whose parameters, before any array is looked at
    if meta.get("controller") != controller.name:
        raise ParameterError(f"{path} holds {meta.get('controller')!r} parameters, the controller is "
                             f"{controller.name!r}: parameters load only into the learner that learned them")
    saved = meta.get("structure") or {}
    mine = json.loads(json.dumps(controller.structure()))
    notes = []
    for key in sorted(set(saved) | set(mine)):
        if saved.get(key) != mine.get(key):
            if key in STRUCTURE_KEYS_FREE:
                notes.append(f"{key}: file {saved.get(key)!r}, now {mine.get(key)!r}")
            else:
                raise ParameterError(f"{path}: structure entry {key!r} is {saved.get(key)!r} in the file but "
                                     f"{mine.get(key)!r} in the {controller.name} controller")
    if model_path is not None and meta.get("model_sha256") not in (None, file_sha256(model_path)):
        notes.append(f"model: learned on {meta.get('model_file')!r} (sha256 {str(meta.get('model_sha256'))[:12]}), "
                     f"now {pathlib.Path(model_path).name!r}")
    params, meta = read_params(path, expected=controller.param_shapes(), n_arms=controller.n_arms)
    controller.load_params(params)
    return meta, notes
