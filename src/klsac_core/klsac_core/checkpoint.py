"""Atomic, pickle-free checkpoint directories.

A checkpoint is a directory of named files plus ``manifest.json`` holding each file's
SHA-256. It is written to a temporary sibling directory (every file fsync'ed), which then
replaces the target with ``os.replace``; a previous checkpoint at the target is moved
aside first and deleted afterwards, so a crash leaves either the old or the new
checkpoint complete. Reading verifies the manifest and every hash, so a truncated or
corrupted file is reported as a :class:`~klsac_core.errors.CheckpointError` naming it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from .errors import CheckpointError

__all__ = ["FORMAT", "fsync_dir", "read_checkpoint", "write_checkpoint"]

FORMAT = "klsac-checkpoint-v1"
MANIFEST = "manifest.json"


def fsync_dir(path: Path) -> None:
    """fsync a directory so a rename inside it survives a crash (best effort)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_checkpoint(directory: str | Path, files: Mapping[str, bytes]) -> Path:
    """Atomically write ``files`` (name -> content) as checkpoint ``directory``.

    Returns:
        The checkpoint path.
    """
    target = Path(directory).resolve()
    target.parent.mkdir(parents=True, exist_ok=True)
    for name in files:
        if "/" in name or name in ("", ".", "..", MANIFEST):
            raise ValueError(f"files: invalid checkpoint file name {name!r}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        entries: dict[str, dict[str, object]] = {}
        manifest = {"format": FORMAT, "files": entries}
        for name, data in files.items():
            path = tmp / name
            with open(path, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            entries[name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
        with open(tmp / MANIFEST, "w", encoding="utf-8") as fh:
            json.dump(manifest, fh, indent=1, sort_keys=True)
            fh.flush()
            os.fsync(fh.fileno())
        fsync_dir(tmp)
        old: Path | None = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.replace(target, old / "ckpt")
        os.replace(tmp, target)
        fsync_dir(target.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


def _safe_name(name: str) -> bool:
    """A plain file name inside the checkpoint directory (no path, not the manifest)."""
    return "/" not in name and "\\" not in name and name not in ("", ".", "..", MANIFEST)


def read_checkpoint(directory: str | Path, names: Iterable[str] | None = None) -> dict[str, bytes]:
    """Read and verify checkpoint ``directory``.

    Args:
        directory: checkpoint path.
        names: files to return (default: all files in the manifest).

    Raises:
        CheckpointError: the directory, manifest or a file is missing, or a hash mismatches.
    """
    root = Path(directory)
    if not root.is_dir():
        raise CheckpointError(f"checkpoint {root}: directory not found")
    try:
        manifest = json.loads((root / MANIFEST).read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise CheckpointError(f"checkpoint {root}: {MANIFEST} is missing") from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"checkpoint {root}: {MANIFEST} is corrupted ({err})") from err
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {root}: unknown format (expected {FORMAT})")
    entries = manifest.get("files", {})
    if not isinstance(entries, dict) or not all(
        isinstance(k, str) and _safe_name(k) and isinstance(v, dict) and isinstance(v.get("sha256"), str)
        and isinstance(v.get("bytes"), int) for k, v in entries.items()
    ):
        raise CheckpointError(f"checkpoint {root}: {MANIFEST} has the wrong shape (expected files: "
                              "{name: {sha256: str, bytes: int}} with plain file names)")
    wanted = list(entries) if names is None else list(names)
    out: dict[str, bytes] = {}
    for name in wanted:
        if name not in entries:
            raise CheckpointError(f"checkpoint {root}: {name} is not listed in {MANIFEST}")
        try:
            data = (root / name).read_bytes()
        except FileNotFoundError as err:
            raise CheckpointError(f"checkpoint {root}: file {name} is missing") from err
        if hashlib.sha256(data).hexdigest() != entries[name]["sha256"]:
            raise CheckpointError(
                f"checkpoint {root}: file {name} is corrupted (SHA-256 mismatch, "
                f"{len(data)} bytes, expected {entries[name]['bytes']})"
            )
        out[name] = data
    return out
