"""The per-step record topics survive late matching (ur5_sim_bridge.conversions.record_qos).

DDS discovery is not symmetric: a reader can see a writer before the writer has matched the
reader, and a VOLATILE writer drops what it writes in that gap for that reader. The records'
writers are TRANSIENT_LOCAL, so a reader that asks for history (the evaluator) gets every
record written before the match; a default reader gets only what comes after it joined.
"""

from __future__ import annotations

from typing import Any

import pytest
from ros_helpers import spin_for, spin_until

pytestmark = pytest.mark.ros


def test_a_reader_matched_late_gets_the_records_written_before(ros: Any) -> None:
    from klsac_interfaces.msg import TaskStatus
    from ur5_sim_bridge.conversions import record_qos, record_writer_qos

    node = ros.create_node("record_qos_check")
    try:
        pub = node.create_publisher(TaskStatus, "/klsac/test/records", record_writer_qos())
        for step in range(5):  # nobody listens yet
            pub.publish(TaskStatus(episode=1, step=step))
        history: list[int] = []
        volatile: list[int] = []
        node.create_subscription(TaskStatus, "/klsac/test/records", lambda m: history.append(m.step),
                                 record_qos(history=True))
        node.create_subscription(TaskStatus, "/klsac/test/records", lambda m: volatile.append(m.step), record_qos())
        assert spin_until(node, lambda: pub.get_subscription_count() == 2, 10.0)
        assert spin_until(node, lambda: len(history) == 5, 10.0), history
        pub.publish(TaskStatus(episode=1, step=5))
        assert spin_until(node, lambda: len(history) == 6 and len(volatile) == 1, 10.0), (history, volatile)
        spin_for(node, 0.3)  # nothing else arrives
        assert history == [0, 1, 2, 3, 4, 5]
        assert volatile == [5]
    finally:
        node.destroy_node()
