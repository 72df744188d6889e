"""Model files: ``.npz`` of plain arrays plus JSON metadata, loaded without pickle.

Layout of a file written by :func:`save_model_file`:

* ``__meta__``: a 0-d unicode array holding JSON with ``format`` (the string
  ``"stable_ds_ros.model"``), ``format_version``, ``kind`` (which estimator), ``shapes``
  (the shape of every array, checked on load) and whatever metadata the estimator adds
  (config, target, normalisation, training figures);
* every other entry: a float or int array named by the estimator.

Files are written atomically (temporary file in the same folder, then ``os.replace``), so a
reader never sees a half-written model.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

FORMAT = "stable_ds_ros.model"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file that cannot be read: missing, truncated, of another format or tampered."""


def jsonable(value, finite: bool = False):
    """``value`` with numpy arrays and scalars turned into lists and Python numbers.

    Mappings become dicts with string keys and tuples lists, recursively. With ``finite``,
    NaN and inf become None (strict JSON, e.g. for a status message); otherwise they stay
    (``json`` writes them as ``NaN``/``Infinity`` and reads them back).
    """
    if isinstance(value, Mapping):
        return {str(k): jsonable(v, finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v, finite) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), finite) if finite else value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if finite and isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def save_model_file(path, kind: str, arrays: Mapping[str, np.ndarray], meta: Mapping) -> Path:
    """Write ``arrays`` and JSON ``meta`` to ``path`` atomically; return the path.

    Parameters
    ----------
    path : str or Path
        Target file; ``.npz`` is appended by numpy if missing, so pass a name ending in it.
    kind : str
        Estimator kind stored in the metadata and checked by :func:`load_model_file`.
    arrays : mapping of str to ndarray
        Plain numeric arrays (no object arrays).
    meta : mapping
        JSON-serialisable metadata.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"model path must end in .npz, got {str(path)!r}")
    plain = {}
    for name, value in arrays.items():
        array = np.asarray(value)
        if array.dtype.kind not in "biuf":
            raise TypeError(f"model array {name!r} must be numeric, got dtype {array.dtype}")
        if name == "__meta__":
            raise ValueError("'__meta__' is reserved for the metadata")
        plain[name] = array
    header = dict(meta)
    header.update(format=FORMAT, format_version=FORMAT_VERSION, kind=kind,
                  shapes={name: list(a.shape) for name, a in plain.items()})
    text = json.dumps(header, sort_keys=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            np.savez(stream, __meta__=np.array(text), **plain)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_model_file(path, kind: str | None = None) -> tuple[dict[str, np.ndarray], dict]:
    """Read a file written by :func:`save_model_file`; return ``(arrays, meta)``.

    Raises
    ------
    ModelFileError
        Missing or unreadable file, not a model file, another format version, another
        ``kind`` than requested, or an array whose shape differs from the recorded one.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            names = list(data.files)
            if "__meta__" not in names:
                raise ModelFileError(f"{str(path)!r} is not a stable_ds_ros model file "
                                     "(no __meta__ entry)")
            meta = json.loads(str(data["__meta__"]))
            arrays = {name: data[name] for name in names if name != "__meta__"}
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as exc:
        raise ModelFileError(f"model file {str(path)!r} is truncated or corrupted: {exc}") from exc
    if meta.get("format") != FORMAT:
        raise ModelFileError(f"{str(path)!r} is not a stable_ds_ros model file "
                             f"(format {meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{str(path)!r} has model format version {meta.get('format_version')!r}; "
            f"this stable_ds_ros reads version {FORMAT_VERSION}")
    if kind is not None and meta.get("kind") != kind:
        raise ModelFileError(f"{str(path)!r} holds a {meta.get('kind')!r} model, "
                             f"expected {kind!r}")
    shapes = meta.get("shapes", {})
    if set(shapes) != set(arrays):
        raise ModelFileError(f"{str(path)!r}: arrays {sorted(arrays)} do not match the recorded "
                             f"{sorted(shapes)}")
    for name, array in arrays.items():
        if list(array.shape) != list(shapes[name]):
            raise ModelFileError(f"{str(path)!r}: array {name!r} has shape {array.shape}, "
                                 f"the file records {tuple(shapes[name])}")
    return arrays, meta
