"""Atomic, pickle-free checkpoint directories.

A checkpoint is a directory of named files plus ``manifest.json`` holding each file's
SHA-256. It is written to a temporary sibling directory (every file fsync'ed), which then
replaces the target with ``os.replace``; a previous checkpoint at the target is moved
aside first and deleted afterwards, so a crash leaves either the old or the new
checkpoint complete. Reading verifies the manifest and every hash, so a truncated or
corrupted file is reported as a :class:`~klsac_core.errors.CheckpointError` naming it.

The hashes catch accidents, not tampering: whoever can rewrite a file can rewrite the
manifest. With a signing key (:func:`sign_checkpoint`, ``klsac sign``, ``klsac export
--key-file``, ``trainer_node signing_key_file``) the manifest carries an HMAC-SHA256 over its
canonical JSON (format and every file's name, size and SHA-256); a reader given the key
(``read_checkpoint(key=...)``, ``policy_node signing_key_file``) refuses an unsigned
checkpoint, a wrong key and any changed byte.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from .errors import CheckpointError

__all__ = ["FORMAT", "fsync_dir", "load_signing_key", "read_checkpoint", "sign_checkpoint", "verify_signature",
           "write_checkpoint"]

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


#: Manifest key of the signature (hex HMAC-SHA256 of :func:`_signed_bytes`).
SIGNATURE = "hmac_sha256"
_MIN_KEY_BYTES = 16


def load_signing_key(path: str | Path) -> bytes:
    """The key in file ``path`` (its bytes, surrounding whitespace stripped).

    Raises:
        CheckpointError: the file cannot be read or holds fewer than 16 bytes.
    """
    try:
        key = Path(path).read_bytes().strip()
    except OSError as err:
        raise CheckpointError(f"signing key {path}: cannot read ({err.strerror})") from err
    if len(key) < _MIN_KEY_BYTES:
        raise CheckpointError(f"signing key {path}: {len(key)} bytes, need at least {_MIN_KEY_BYTES}")
    return key


def _signed_bytes(manifest: Mapping[str, object]) -> bytes:
    body = {k: v for k, v in manifest.items() if k != SIGNATURE}
    return json.dumps(body, sort_keys=True, separators=(",", ":")).encode("utf-8")


def _signature(manifest: Mapping[str, object], key: bytes) -> str:
    return hmac.new(key, _signed_bytes(manifest), hashlib.sha256).hexdigest()


def sign_checkpoint(directory: str | Path, key: bytes) -> Path:
    """Add (or replace) the HMAC of checkpoint ``directory``'s manifest, after verifying
    every file; the manifest is replaced atomically.

    Raises:
        CheckpointError: the checkpoint does not verify, or the key is too short.
    """
    if len(key) < _MIN_KEY_BYTES:
        raise CheckpointError(f"signing key: {len(key)} bytes, need at least {_MIN_KEY_BYTES}")
    root = Path(directory)
    read_checkpoint(root)  # every file matches its hash
    manifest = json.loads((root / MANIFEST).read_text(encoding="utf-8"))
    manifest[SIGNATURE] = _signature(manifest, key)
    fd, tmp = tempfile.mkstemp(prefix=f".{MANIFEST}.", dir=root)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(manifest, fh, indent=1, sort_keys=True)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, root / MANIFEST)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(root)
    return root


def verify_signature(directory: str | Path, key: bytes) -> None:
    """Check the manifest's HMAC with ``key`` (the files' hashes are checked by
    :func:`read_checkpoint`).

    Raises:
        CheckpointError: unsigned, or signed with another key / changed since.
    """
    root = Path(directory)
    try:
        manifest = json.loads((root / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise CheckpointError(f"checkpoint {root}: {MANIFEST} unreadable ({err})") from err
    if not isinstance(manifest, dict):
        raise CheckpointError(f"checkpoint {root}: {MANIFEST} has the wrong shape")
    _check_signature(root, manifest, key)


def _check_signature(root: Path, manifest: Mapping[str, object], key: bytes) -> None:
    sig = manifest.get(SIGNATURE)
    if not isinstance(sig, str):
        raise CheckpointError(f"checkpoint {root}: not signed, and a signing key is configured")
    if not hmac.compare_digest(sig, _signature(manifest, key)):
        raise CheckpointError(f"checkpoint {root}: signature mismatch (another key, or changed since signing)")


def _safe_name(name: str) -> bool:
    """A plain file name inside the checkpoint directory (no path, not the manifest)."""
    return "/" not in name and "\\" not in name and name not in ("", ".", "..", MANIFEST)


def read_checkpoint(directory: str | Path, names: Iterable[str] | None = None,
                    key: bytes | None = None) -> dict[str, bytes]:
    """Read and verify checkpoint ``directory``.

    Args:
        directory: checkpoint path.
        names: files to return (default: all files in the manifest).
        key: signing key: the manifest's HMAC must verify with it (None: not checked).

    Raises:
        CheckpointError: the directory, manifest or a file is missing, or a hash (or, with
            ``key``, the signature) does not match.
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
    if key is not None:  # on this very manifest, whose hashes are checked below
        _check_signature(root, manifest, key)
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
