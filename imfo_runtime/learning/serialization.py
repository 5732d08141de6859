"""One-file, pickle-free storage of named arrays + a JSON header (schema version, sha256).

File layout: a NumPy ``.npz`` archive (uncompressed zip of ``.npy`` members with fixed time
stamps, read with ``np.load(allow_pickle=False)``) whose member ``__header__`` is the UTF-8 JSON header as a uint8 array and
whose other members are the payload arrays. The header carries ``format``, ``schema_version``,
``sha256`` (of the payload: every array's name, dtype, shape and bytes, in sorted name order) and
free metadata. Reading checks, in order: the file is a zip archive (else "not an npz"), it is
complete (else "truncated or damaged"), the header parses, the format and schema version match,
and the checksum matches (a flipped byte inside an array is caught by zip's CRC-32 or by the
sha256, both reported as a checksum mismatch).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from imfo_runtime.atomic import atomic_path
from imfo_runtime.errors import InputError

__all__ = [
    "HEADER_KEY",
    "payload_sha256",
    "read_archive",
    "write_archive",
]

HEADER_KEY = "__header__"
_ZIP_MAGIC = b"PK\x03\x04"


def payload_sha256(arrays: Mapping[str, np.ndarray]) -> str:
    """sha256 over every array's name, dtype, shape and C-order bytes, in sorted name order."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        array = np.asarray(arrays[name])
        digest.update(name.encode("utf-8") + b"\0")
        digest.update(array.dtype.str.encode("ascii") + b"\0")
        digest.update(repr(tuple(array.shape)).encode("ascii") + b"\0")
        digest.update(array.tobytes())
    return digest.hexdigest()


def write_archive(path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray], *,
                  file_format: str, schema_version: int, meta: Mapping[str, Any]) -> Path:
    """Write ``arrays`` and a JSON header (with checksum) atomically to one ``.npz`` file."""
    arrays = {name: np.asarray(value) for name, value in arrays.items()}
    for name, array in arrays.items():
        if array.dtype == object or name == HEADER_KEY:
            raise InputError(f"array {name!r}: object arrays and the name {HEADER_KEY!r} "
                             "cannot be stored")
    header = {"format": file_format, "schema_version": int(schema_version),
              "sha256": payload_sha256(arrays), "meta": dict(meta)}
    header_bytes = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"),
                                 dtype=np.uint8)
    buffer = io.BytesIO()
    # np.savez stamps every member with the current time; fixed stamps give the same bytes for
    # the same model (same seed, same file).
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, array in [(HEADER_KEY, header_bytes), *sorted(arrays.items())]:
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with archive.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(array),
                                          allow_pickle=False)
    target = Path(path)
    with atomic_path(target, suffix=".npz") as tmp:
        tmp.write_bytes(buffer.getvalue())
    return target


def read_archive(path: str | os.PathLike[str], *, file_format: str,
                 schema_version: int | tuple[int, ...]
                 ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and verify a file written by :func:`write_archive`.

    Args:
        path: the file.
        file_format: the header's ``format`` it must name.
        schema_version: the version it must carry, or the versions the caller reads.

    Returns:
        (arrays, header) with the header's ``meta`` under ``header["meta"]``.

    Raises:
        FileNotFoundError: no such file.
        InputError: anything else wrong, with a one-line reason.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file '{path}': no such file")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != _ZIP_MAGIC:
        raise InputError(f"model file '{path}': not an npz archive (first bytes {magic!r}; "
                         f"expected a {file_format} file written by save_model)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = list(archive.files)
            if HEADER_KEY not in names:
                raise InputError(f"model file '{path}': no {HEADER_KEY} entry; not a "
                                 f"{file_format} file")
            loaded = {name: archive[name] for name in names}
    except InputError:
        raise
    except zipfile.BadZipFile as exc:
        reason = str(exc).splitlines()[0]
        if "CRC" in reason:
            raise InputError(f"model file '{path}': checksum mismatch ({reason}); the file is "
                             "corrupt") from None
        raise InputError(f"model file '{path}': truncated or damaged npz ({reason})") from None
    except (ValueError, OSError, EOFError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"model file '{path}': truncated or damaged npz ({reason})") from None
    try:
        header = json.loads(loaded.pop(HEADER_KEY).tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        reason = getattr(exc, "msg", None) or type(exc).__name__
        raise InputError(f"model file '{path}': header is not valid JSON ({reason})") from None
    if not isinstance(header, dict) or header.get("format") != file_format:
        found = header.get("format") if isinstance(header, dict) else None
        raise InputError(f"model file '{path}': format {found!r} is not {file_format!r}")
    readable = (schema_version,) if isinstance(schema_version, int) else tuple(schema_version)
    if header.get("schema_version") not in readable:
        raise InputError(f"model file '{path}': schema_version {header.get('schema_version')!r} "
                         f"is not supported (this version reads "
                         f"{', '.join(str(v) for v in readable)})")
    if header.get("sha256") != payload_sha256(loaded):
        raise InputError(f"model file '{path}': checksum mismatch (sha256 of the arrays differs "
                         "from the header); the file is corrupt")
    return loaded, header
