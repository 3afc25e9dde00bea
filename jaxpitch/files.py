"""Atomic file writing, and one run per output folder: an interrupted run never leaves a half-written output.

A job holds its folder's lock (:func:`output_lock`) while it runs and lists what it wrote in
the folder's manifest, so a later run removes only files an earlier run listed.

File I/O only; never imported by the core modules.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import secrets
import time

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


# ------------------------------------------------------------------------------ one run per output folder
#: The lock file a job holds in its output folder while it runs (flock: released by the kernel when
#: the process ends, however it ends, so a killed run never leaves a stale lock).
LOCK_NAME = ".jaxpitch.lock"
#: The list of the files a run wrote, so that a later run removes only what an earlier one made.
MANIFEST_NAME = "manifest.json"


class OutputInUse(OSError):
    """Another running job holds the output folder's lock."""


@contextlib.contextmanager
def output_lock(folder, job: str, option: str = "--out"):
    """Hold ``folder``'s lock while the block runs; raises :class:`OutputInUse` when another run holds it.

    Two jobs on one folder would delete or interleave each other's files; the second is refused at
    once with a line naming the folder, ``option`` and the run holding it (its pid, job and start).
    The folder is created. The lock file stays (removing it would let a third run lock a new file
    while the second holds the old one); its content names the holder.

    Args: folder: the output folder; job: this run's name for the holder line; option: the
    command-line option that named the folder.
    """
    import fcntl

    folder = os.fspath(folder)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise NotADirectoryError(f"{option} {folder}: expected a folder, found a file")
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, LOCK_NAME)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 400).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise OutputInUse(f"{option} {folder}: in use by another run ({holder}); wait for it to finish or give "
                          f"another {option}") from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}, {job}, started {time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode())
        yield path
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def read_manifest(folder) -> set:
    """The relative paths an earlier run listed in ``folder``'s :data:`MANIFEST_NAME`; empty when none or unreadable.

    An unreadable manifest lists nothing, so nothing is removed on its account.
    """
    try:
        with open(os.path.join(os.fspath(folder), MANIFEST_NAME)) as f:
            files = json.load(f).get("files", [])
    except (OSError, ValueError, AttributeError):
        return set()
    return {os.path.normpath(p) for p in files if isinstance(p, str) and not os.path.isabs(p) and ".." not in p.split("/")}


def write_manifest(folder, paths, job: str) -> str:
    """Write ``folder``'s :data:`MANIFEST_NAME`: the files of ``paths`` (absolute or relative) below it, atomically."""
    folder = os.path.abspath(os.fspath(folder))
    rel = sorted({os.path.relpath(os.path.abspath(p), folder) for p in paths})
    return atomic_write_json(os.path.join(folder, MANIFEST_NAME), {"job": job, "files": rel})
