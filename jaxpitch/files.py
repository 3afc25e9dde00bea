"""Atomic file writing: an interrupted run never leaves a half-written output.

File I/O only; never imported by the core modules.
"""

from __future__ import annotations

import io
import json
import os
import re
import secrets

import numpy as np


def atomic_write_with(path, write, suffix: str = "") -> str:
    """Call write(tmp_path) on a new file beside ``path``, then os.replace it onto ``path``.

    The temporary file is created with mode 0o666 minus the umask (as a plain
    open would), named ``.<name>.<random>.tmp<suffix>`` in the same folder (so
    the replace is atomic), and removed if writing fails. An OSError while
    writing (a full disk, a read-only folder) is re-raised naming ``path``: the
    earlier file at ``path``, if any, is left as it was.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    base = os.path.splitext(os.path.basename(path))[0]
    for _ in range(100):
        tmp = os.path.join(folder, f".{base}.{secrets.token_hex(4)}.tmp{suffix}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover
        raise FileExistsError(f"could not create a temporary file beside {path}")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.remove(tmp)
        if isinstance(e, OSError) and e.errno is not None:
            raise OSError(e.errno, f"{e.strerror}; {path} was not written", path) from e
        raise
    return path


def atomic_write_bytes(path, data: bytes) -> str:
    """Atomically write ``data`` to ``path`` (see :func:`atomic_write_with`)."""

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)

    return atomic_write_with(path, write, os.path.splitext(os.fspath(path))[1])


def atomic_write_text(path, text: str) -> str:
    """Atomically write UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj) -> str:
    """Atomically write JSON (indented; NaN written as null)."""

    def clean(x):
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, (np.floating, float)):
            return None if not np.isfinite(x) else float(x)
        if isinstance(x, (np.integer,)):
            return int(x)
        if isinstance(x, (np.bool_,)):
            return bool(x)
        if isinstance(x, np.ndarray):
            return clean(x.tolist())
        return x

    return atomic_write_text(path, json.dumps(clean(obj), indent=1) + "\n")


def atomic_save_npz(path, **arrays) -> str:
    """Atomically write a compressed .npz of numpy arrays."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return atomic_write_bytes(path, buf.getvalue())


#: Names of the temporaries of :func:`atomic_write_with`.
_TEMPORARY = re.compile(r"^\..+\.[0-9a-f]{8}\.tmp[^/]*$")


def remove_stale_temporaries(folder) -> list:
    """Remove temporaries an interrupted (killed) writer left in ``folder``; returns their names.

    Only files named like :func:`atomic_write_with`'s temporaries (``.<name>.<8 hex>.tmp<ext>``)
    are touched. Call it at the start of a run that owns the folder.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        return []
    gone = []
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name)
        if _TEMPORARY.match(name) and os.path.isfile(path):
            os.remove(path)
            gone.append(name)
    return gone
