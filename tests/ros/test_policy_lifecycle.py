"""policy_node ``managed:=true`` (issue 16 #9): arming is the ROS 2 lifecycle.

The node runs as its own process; this test is a client of the documented interfaces only:
``lifecycle_msgs/srv/ChangeState`` on ``/policy_node/change_state``,
``lifecycle_msgs/srv/GetState`` on ``/policy_node/get_state``, ``~/arm``, and the node's
topics (fed and recorded by :class:`test_policy_node.Feeder`). The tests share one node
and run in file order: unconfigured -> configure fails -> configure, activate, deactivate,
cleanup -> shutdown.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest
from ros_helpers import logs_of, spin_for, spin_until, write_random_checkpoint
from test_policy_node import TIMEOUT, Feeder

CONTROLLER = "/forward_position_controller/commands"
STATUS = "policy_node: policy"


class Lifecycle:
    """Client of a managed node's lifecycle services (what ``ros2 lifecycle`` calls)."""

    def __init__(self, node: Any, name: str = "/policy_node") -> None:
        from lifecycle_msgs.srv import ChangeState, GetState
        from std_srvs.srv import SetBool

        self.node = node
        self._change = node.create_client(ChangeState, f"{name}/change_state")
        self._get = node.create_client(GetState, f"{name}/get_state")
        self._arm = node.create_client(SetBool, f"{name}/arm")

    def _call(self, client: Any, request: Any, attempts: int = 1) -> Any:
        assert client.wait_for_service(timeout_sec=30.0), f"no service {client.srv_name}"
        for _ in range(attempts):
            future = client.call_async(request)
            if spin_until(self.node, future.done, 20.0):
                return future.result()
        raise AssertionError(f"{client.srv_name}: no answer")

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState

        # get_state is read-only, so it may be asked again: the first request right after
        # discovery can go unanswered under load (the server's reply writer not matched yet;
        # seen once in make test, 2026-12-25). change_state is never re-sent.
        return str(self._call(self._get, GetState.Request(), attempts=2).current_state.label)

    def change(self, transition_id: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        return bool(self._call(self._change, ChangeState.Request(transition=Transition(id=transition_id))).success)

    def arm(self, value: bool) -> Any:
        from std_srvs.srv import SetBool

        return self._call(self._arm, SetBool.Request(data=value))


@pytest.fixture(scope="module")
def checkpoint_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the node's ``checkpoint`` parameter points; nothing there at start."""
    return tmp_path_factory.mktemp("managed") / "policy"


@pytest.fixture(scope="module")
def managed(ros: Any, launch_module: Any, checkpoint_dir: Path) -> Any:
    sup = launch_module(
        "sim_realtime",
        [
            ("policy_node", "managed", True),
            ("policy_node", "checkpoint", str(checkpoint_dir)),
            ("policy_node", "use_sim_time", False),
            ("policy_node", "use_status", False),
            ("policy_node", "command_interface", "forward_position"),
            ("policy_node", "forward_rate", 0.0),  # one message per decision (streaming: its own test)
            ("policy_node", "input_timeout", TIMEOUT),
            ("policy_node", "log_throttle", 0.0),
        ],
        only=["policy_node"],
    )
    from diagnostic_msgs.msg import DiagnosticArray

    feeder = Feeder(ros)
    diagnostics: list[Any] = []
    feeder.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    lifecycle = Lifecycle(feeder.node)
    assert lifecycle._get.wait_for_service(timeout_sec=60.0), logs_of(sup)
    yield feeder, lifecycle, diagnostics, sup
    feeder.node.destroy_node()


def _log(sup: Any) -> str:
    return (Path(sup.log_dir) / "policy_node.log").read_text()


def _latest_status(feeder: Any, diagnostics: list[Any], after: int) -> tuple[int, str, dict[str, str]]:
    """The first policy status published after ``after`` messages."""
    def found() -> list[Any]:
        return [s for m in diagnostics[after:] for s in m.status if s.name == STATUS]

    assert spin_until(feeder.node, lambda: bool(found()), 5.0), "no /diagnostics of the policy"
    st = found()[-1]
    level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
    return level, st.message, {kv.key: kv.value for kv in st.values}


def _feed(feeder: Any, seconds: float) -> None:
    """Inputs as the drivers publish them (~10 Hz here) for ``seconds``."""
    steps = max(1, int(seconds / 0.1))
    for _ in range(steps):
        feeder.step()
        spin_for(feeder.node, 0.05)


def _until_command(feeder: Any, sup: Any, timeout: float = 20.0) -> None:
    """Feed until a command arrives (the subscriptions created at configure need discovery)."""
    n = len(feeder.forward)
    assert spin_until(feeder.node, lambda: (feeder.step(), len(feeder.forward) > n)[1], timeout), logs_of(sup)


@pytest.mark.ros
def test_unconfigured_sends_nothing_and_says_so(managed: Any) -> None:
    feeder, lifecycle, diagnostics, sup = managed
    assert lifecycle.state() == "unconfigured"
    # no checkpoint loaded, nothing subscribed, no controller publisher at all
    assert feeder.node.count_publishers(CONTROLLER) == 0
    assert feeder.node.count_subscribers("/joint_states") == 0
    _feed(feeder, 1.0)
    assert feeder.forward == [] and feeder.decisions == []
    level, message, values = _latest_status(feeder, diagnostics, len(diagnostics))
    assert level == 1 and message == "not commanding: lifecycle:unconfigured"
    assert values["lifecycle_state"] == "unconfigured"
    assert "managed (lifecycle) node, UNCONFIGURED" in _log(sup)


@pytest.mark.ros
def test_invalid_transition_and_arm_are_refused_and_the_node_lives(managed: Any) -> None:
    """activate from unconfigured is no transition (rclpy 7 raised in the service, ending
    the node: ros2/rclpy#1209); ~/arm is not a second way to arm a managed node."""
    from lifecycle_msgs.msg import Transition

    feeder, lifecycle, _, sup = managed
    assert not lifecycle.change(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == "unconfigured" and sup.exited() == []
    answer = lifecycle.arm(True)
    assert not answer.success and "lifecycle transition activate" in answer.message
    assert lifecycle.state() == "unconfigured"
    _feed(feeder, 0.5)
    assert feeder.forward == []


@pytest.mark.ros
def test_configure_with_a_broken_checkpoint_fails_and_the_node_stays_unconfigured(
    managed: Any, checkpoint_dir: Path
) -> None:
    from lifecycle_msgs.msg import Transition

    feeder, lifecycle, _, sup = managed
    assert not checkpoint_dir.exists()
    assert not lifecycle.change(Transition.TRANSITION_CONFIGURE)  # no such directory
    checkpoint_dir.mkdir()
    (checkpoint_dir / "manifest.json").write_text("{not json")
    assert not lifecycle.change(Transition.TRANSITION_CONFIGURE)  # corrupted
    assert lifecycle.state() == "unconfigured" and sup.exited() == []
    failed = "lifecycle configure FAILED, still unconfigured: CheckpointError"
    # the node's log lines lag its service replies under load
    assert spin_until(feeder.node, lambda: _log(sup).count(failed) == 2, 10.0), _log(sup)[-2000:]
    assert feeder.node.count_publishers(CONTROLLER) == 0
    _feed(feeder, 0.5)
    assert feeder.forward == []
    shutil.rmtree(checkpoint_dir)


@pytest.mark.ros
def test_configure_activate_commands_and_deactivate_stops_them(managed: Any, checkpoint_dir: Path) -> None:
    """configure (the checkpoint now on disk) -> inactive, silent; activate -> clamped
    commands on the controller topic; deactivate -> none after it returned; ~/arm does not
    arm an inactive node; cleanup releases the subscriptions."""
    from lifecycle_msgs.msg import Transition

    feeder, lifecycle, diagnostics, sup = managed
    write_random_checkpoint(checkpoint_dir)
    assert lifecycle.change(Transition.TRANSITION_CONFIGURE), logs_of(sup)
    assert lifecycle.state() == "inactive"
    assert spin_until(feeder.node, lambda: feeder.node.count_subscribers("/joint_states") > 0
                      and feeder.node.count_publishers(CONTROLLER) > 0, 20.0)
    assert not lifecycle.arm(True).success  # the inactive node stays unarmed
    _feed(feeder, 1.0)
    assert feeder.forward == [] and feeder.decisions == []  # inactive: nothing decided either
    level, message, values = _latest_status(feeder, diagnostics, len(diagnostics))
    assert level == 1 and values["lifecycle_state"] == "inactive" and message.endswith("lifecycle:inactive")
    assert float(values["age_joints"]) < 5.0  # the inputs are received while inactive

    assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == "active"
    _until_command(feeder, sup)
    assert feeder.decisions[-1].sent and feeder.decisions[-1].blocked_reason == ""
    level, message, values = _latest_status(feeder, diagnostics, len(diagnostics))
    assert (level, message, values["lifecycle_state"]) == (0, "commanding", "active")

    # deactivate while the inputs keep coming: once it has returned (plus the delivery of
    # what was in flight), nothing more arrives
    for _ in range(3):
        feeder.step()
        spin_for(feeder.node, 0.05)
    assert lifecycle.change(Transition.TRANSITION_DEACTIVATE)
    _feed(feeder, 0.3)
    n_cmd, n_dec = len(feeder.forward), len(feeder.decisions)
    _feed(feeder, 1.5)
    assert len(feeder.forward) == n_cmd and len(feeder.decisions) == n_dec, "sent after deactivate"
    assert lifecycle.state() == "inactive"

    assert lifecycle.change(Transition.TRANSITION_CLEANUP)
    assert lifecycle.state() == "unconfigured"
    assert spin_until(feeder.node, lambda: feeder.node.count_subscribers("/joint_states") == 0
                      and feeder.node.count_publishers(CONTROLLER) == 0, 20.0)
    lines = ("lifecycle CONFIGURED", "lifecycle ACTIVE: ARMED", "lifecycle INACTIVE: DISARMED",
             "lifecycle UNCONFIGURED (cleanup)")
    # the node's log file can lag the transitions' service replies on a loaded machine
    assert spin_until(feeder.node, lambda: all(line in _log(sup) for line in lines), 10.0), _log(sup)[-3000:]
    log = _log(sup)
    for line in lines:
        assert "[WARN]" in next(x for x in log.splitlines() if line in x), line
    assert sup.exited() == []


@pytest.mark.ros
def test_shutdown_from_active_stops_the_commands(managed: Any) -> None:
    """Last: a finalized node cannot be configured again."""
    from lifecycle_msgs.msg import Transition

    feeder, lifecycle, _, sup = managed
    assert lifecycle.change(Transition.TRANSITION_CONFIGURE), logs_of(sup)
    assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
    _until_command(feeder, sup)
    assert lifecycle.change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert lifecycle.state() == "finalized"
    _feed(feeder, 0.3)
    n = len(feeder.forward)
    _feed(feeder, 1.0)
    assert len(feeder.forward) == n
    assert spin_until(feeder.node, lambda: "lifecycle FINALIZED (shutdown from active)" in _log(sup), 10.0)
    assert sup.exited() == []
