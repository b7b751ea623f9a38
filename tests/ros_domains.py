"""ROS domain ids for tests that start ROS graphs (one home for the rule).

``make test`` runs the suite on several pytest-xdist workers at once. Every graph a test
starts uses discovery limited to localhost and a domain of its own, so two graphs running
at the same time must never share a domain id: each worker draws only ids congruent to its
index modulo the number of workers (``PYTEST_XDIST_WORKER`` = ``gw<k>``,
``PYTEST_XDIST_WORKER_COUNT``; one worker, or no xdist, draws from the whole range). Tests
of one worker run one after another, as in a serial run.
"""

from __future__ import annotations

import os
import random


def worker_slot() -> tuple[int, int]:
    """``(index, count)`` of this pytest-xdist worker; ``(0, 1)`` outside xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    index = int(name[2:]) if name.startswith("gw") and name[2:].isdigit() else 0
    return index % max(count, 1), max(count, 1)


def domain_id(low: int, high: int) -> int:
    """A random domain id in ``[low, high]`` that no other worker of this run can draw."""
    index, count = worker_slot()
    ids = [d for d in range(low, high + 1) if d % count == index]
    if not ids:
        raise ValueError(f"no ROS domain id in [{low}, {high}] for worker {index} of {count}")
    return random.SystemRandom().choice(ids)
