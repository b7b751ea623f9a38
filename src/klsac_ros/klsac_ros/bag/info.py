"""``info``: what a bag holds, like ``ros2 bag info``; damaged bags report their readable part."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .errors import BagCorruptError
from .reader import REPAIR_HINT, BagReader
from .repair import salvage, salvage_report

__all__ = ["bag_info", "format_info"]


def bag_info(path: str | Path, *, verify: bool = False) -> dict[str, Any]:
    """Summary of a bag as a JSON-able dict.

    A bag that opens gives ``ok: True`` with metadata counts (with ``verify``, every message
    is read too, so damage inside the storage shows). One that does not gives ``ok: False``,
    the error, and what a salvage scan could still read.

    Raises:
        BagNotFoundError: nothing at ``path``.
    """
    try:
        with BagReader(path) as reader:
            info: dict[str, Any] = {
                "path": str(path),
                "ok": True,
                "storage": reader.storage,
                "message_count": reader.message_count,
                "start_ns": reader.start_ns,
                "end_ns": reader.end_ns,
                "duration_s": reader.duration_ns / 1e9,
                "topics": {
                    t.name: {"type": t.msgtype, "count": t.count, "type_hash": t.type_hash}
                    for t in reader.topics.values()
                },
                "problems": [],
            }
            if verify:
                read = sum(1 for _ in reader.messages())
                if read != reader.message_count:
                    info["problems"].append(
                        f"metadata says {reader.message_count} messages, storage holds {read}"
                    )
            return info
    except BagCorruptError as err:
        scan = salvage(path, keep_messages=False)
        report = salvage_report(scan)
        return {
            "path": str(path),
            "ok": False,
            "error": str(err),
            "storage": report["storage"],
            "message_count": report["message_count"],
            "readable": report,
            "topics": report["topics"],
            "problems": report["problems"],
            "hint": REPAIR_HINT.format(bag=path),
        }


def _stamp(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).isoformat(timespec="milliseconds")


def format_info(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`bag_info`'s result."""
    lines = [f"Bag:          {info['path']}", f"Storage:      {info['storage']}"]
    if info["ok"]:
        lines += [
            f"Duration:     {info['duration_s']:.3f} s",
            f"Start:        {_stamp(info['start_ns'])}" if info["message_count"] else "Start:        -",
            f"End:          {_stamp(info['end_ns'])}" if info["message_count"] else "End:          -",
            f"Messages:     {info['message_count']}",
        ]
    else:
        lines += [
            "Status:       DAMAGED - " + info["error"],
            f"Readable:     {info['message_count']} message(s)",
        ]
    lines.append("Topics:")
    width = max((len(n) for n in info["topics"]), default=0)
    for name, topic in sorted(info["topics"].items()):
        lines.append(f"  {name:<{width}}  {topic['count']:>8}  {topic['type']}")
    for problem in info.get("problems", []):
        lines.append(f"Problem:      {problem}")
    if not info["ok"]:
        lines.append(f"Hint:         {info['hint']}")
    return "\n".join(lines)
