"""What every benchmark script ends with: the machine it ran on, the commit it ran at, and
its results written atomically (a reader never sees half a file; a crash leaves the old one).

Light on purpose (no torch or klsac import at module level): a script that only reports
imports this, not ``bench_core``'s micro-benchmarks.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder, fsync'd, then
    renamed over it (``os.replace`` is atomic on POSIX)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
        tmp = Path(f.name)
    os.replace(tmp, path)


def git_commit(root: Path = ROOT) -> str:
    """The checked-out commit (``git rev-parse HEAD``; "" outside a git checkout)."""
    return subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=False).stdout.strip()


def write_results(stem: Path | str, res: dict[str, Any], markdown: str) -> None:
    """``STEM.json`` (``res``, indented) and ``STEM.md``, each atomically."""
    atomic_write(Path(f"{stem}.json"), json.dumps(res, indent=1))
    atomic_write(Path(f"{stem}.md"), markdown)


def machine() -> dict[str, Any]:
    """The machine a result was measured on: CPU, cores, versions, thread settings, load."""
    import numpy as np
    import torch

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {
        "cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
        "torch": torch.__version__, "numpy": np.__version__,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "torch_threads": torch.get_num_threads(),
        "loadavg_at_start": [round(x, 2) for x in load],
    }
