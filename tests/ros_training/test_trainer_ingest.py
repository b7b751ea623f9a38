"""trainer_node as a separate process fed by test-side publishers: counts, malformed
transitions, two workers, diagnostics, late-joining weights subscribers."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import Procs, read_json, trainer_args, wait_until

pytestmark = pytest.mark.ros

#: Ingestion only: the warm-up is never reached, so no update competes for the CPU.
NO_UPDATES = {"klsac": {"agent": {"warmup_steps": 100000}}, "trainer": {"diagnostics_period": 0.2}}


def _diag(mon: Path) -> dict[str, str]:
    try:
        return read_json(mon)["diagnostics"]
    except (OSError, ValueError):
        return {}


def test_counts_match_and_malformed_are_rejected(procs: Procs, tmp_path: Path) -> None:
    from rt_publisher import MALFORMED  # needs the activated workspace (klsac_interfaces)

    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(None, NO_UPDATES, ("w0", "w1")))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    p0 = procs.script("pub_w0", "rt_publisher", "--worker", "w0", "--count", "3000", "--malformed",
                      "--out", str(tmp_path / "p0.json"))
    p1 = procs.script("pub_w1", "rt_publisher", "--worker", "w1", "--count", "2000", "--seed", "1",
                      "--out", str(tmp_path / "p1.json"))
    assert p0.wait(120) == 0, p0.tail()
    assert p1.wait(120) == 0, p1.tail()
    r0 = read_json(tmp_path / "p0.json")
    assert r0["acked"] and read_json(tmp_path / "p1.json")["acked"]
    n_bad = r0["sent_malformed"]
    assert n_bad == len(MALFORMED)

    ok = wait_until(lambda: _diag(mon).get("accepted") == "5000" and _diag(mon).get("rejected") == str(n_bad)
                    and _diag(mon).get("transitions") == "5000", 60)
    d = _diag(mon)
    assert ok, f"diagnostics: {d}\n{procs.logs()}"
    # every published valid transition received, none lost, per worker
    assert d["received_w0"] == "3000" and d["received_w1"] == "2000"
    assert d["lost"] == "0"
    assert d["transitions"] == "5000" and d["buffer_size"] == "5000"
    expected: dict[str, int] = {}
    for reason in MALFORMED.values():
        expected[reason] = expected.get(reason, 0) + 1
    for reason, n in expected.items():
        assert d[f"rejected_{reason}"] == str(n), (reason, d)
    assert d["trainer_thread_alive"] == "true"
    assert "rejected transition from /w0/klsac/transitions" in trainer.output  # throttled log line

    # still alive and ingesting after the malformed ones
    p2 = procs.script("pub_w0b", "rt_publisher", "--worker", "w0", "--count", "500", "--first-seq", "3000",
                      "--out", str(tmp_path / "p2.json"))
    assert p2.wait(120) == 0, p2.tail()
    assert wait_until(lambda: _diag(mon).get("accepted") == "5500" and _diag(mon).get("transitions") == "5500",
                      30), _diag(mon)
    assert trainer.alive()

    # a late joiner gets the latest weights (transient_local)
    late = tmp_path / "late.json"
    procs.script("late", "rt_monitor", "--out", str(late))
    assert wait_until(lambda: late.exists() and read_json(late)["weights"] is not None, 30)
    w = read_json(late)["weights"]
    assert w["version"] == 0 and w["bytes"] > 1000 and w["format"] == "klsac_core.ActorPolicy.state_bytes"
