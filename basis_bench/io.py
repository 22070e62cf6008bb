"""Writing files so that nothing half-written is ever read, and the checksums that name data.

Every artefact basis-bench writes (records, references, datasets' side files, pre-trained
states, expert checkpoints) goes through :func:`atomic_write`: a temporary file in the target's
folder, flushed and fsynced, then ``os.replace``; a crash leaves the old file or the new one,
never a mix, and the temporary file is removed on any error. JSON is written with sorted keys,
NaN and infinities as ``null``, and read back as data only (no pickle, no constants).
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "JSONFileError",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_json",
    "describe_os_error",
    "json_ready",
    "read_json",
    "sha256_arrays",
    "sha256_file",
    "sha256_json",
]


class JSONFileError(ValueError):
    """A file is not a readable JSON object."""


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> Path:
    """Call ``write(file)`` on a temporary binary file beside ``path``, then move it into place
    atomically (parents are created; the file gets mode 0644)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda file: file.write(data))


def json_ready(value):
    """``value`` as plain JSON data: NaN and infinities become ``None``, numpy scalars and
    arrays plain numbers and lists."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def atomic_write_json(path: str | os.PathLike, data: dict) -> Path:
    """Write ``data`` as indented JSON with sorted keys to ``path`` atomically."""
    text = json.dumps(json_ready(data), indent=2, sort_keys=True, allow_nan=False) + "\n"
    return atomic_write_bytes(path, text.encode("utf-8"))


_CAUSES = {
    errno.ENOSPC: "disk full",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOENT: "no such file or folder",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EISDIR: "is a folder, not a file",
    errno.EIO: "input/output error (a failing disk or a lost network file system)",
    errno.ENAMETOOLONG: "file name too long",
    errno.EMFILE: "too many open files",
    errno.EFBIG: "file too large for the file system",
}


def describe_os_error(error: OSError) -> str:
    """What went wrong with a file, in words: ``"disk full (ENOSPC)"``, ``"permission denied
    (EACCES)"``, ...; the error's own text for a cause without a name here."""
    code = getattr(error, "errno", None)
    name = errno.errorcode.get(code) if isinstance(code, int) else None
    cause = _CAUSES.get(code) or getattr(error, "strerror", None) or str(error) or repr(error)
    return f"{cause} ({name})" if name else cause


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def read_json(path: str | os.PathLike) -> dict:
    """Parse a JSON object from ``path``: data only (no pickle); NaN and Infinity are refused.

    Raises:
        JSONFileError: the file cannot be read, is not JSON, or is not an object.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
        data = json.loads(text, parse_constant=_reject_constant)
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise JSONFileError(f"{path}: not a readable JSON file ({error})") from error
    if not isinstance(data, dict):
        raise JSONFileError(f"{path}: a JSON object was expected, got {type(data).__name__}")
    return data


def sha256_file(path: str | os.PathLike) -> str:
    """The sha256 of a file's bytes (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_json(value) -> str:
    """The sha256 of ``value`` as compact JSON with sorted keys."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def sha256_arrays(*arrays) -> str:
    """The sha256 of the arrays' C-order bytes, one after another."""
    digest = hashlib.sha256()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()
