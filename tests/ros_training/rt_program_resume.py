"""Test-side stand-in for an operator who starts the robot program late.

The sim bridge starts with ``program_running:=false``. This helper watches its
``TaskStatus`` until the first training episode has started (a state at step 0 of an
episode newer than the first one it saw: the worker has reset the simulator) and the simulator, idle because the policy node refuses
to command while the program is stopped, has re-sent that state ``--resends`` times (each
copy is one more refused decision), then sets the sim bridge's ``program_running``
parameter to true (what pressing play on the teach pendant does to the driver's
``robot_program_running``) and exits 0; exit 1 on ``--timeout``.
"""

from __future__ import annotations

import argparse
import time

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from klsac_interfaces.msg import TaskStatus
from ur5_sim_bridge.conversions import record_qos


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ns", required=True, help="the worker's namespace, e.g. /w0")
    ap.add_argument("--resends", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=300.0)
    args = ap.parse_args()
    ns = "/" + args.ns.strip("/")
    rclpy.init()
    node = rclpy.create_node("rt_program_resume")
    seen: dict = {"boot": None, "stamp": None, "copies": 0}

    def on_status(msg: TaskStatus) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if seen["boot"] is None:
            seen["boot"] = int(msg.episode)  # the simulator's own episode, before the worker's reset
        elif seen["stamp"] is None:
            if msg.episode > seen["boot"] and msg.step == 0:
                seen["stamp"] = stamp  # the worker's reset happened: its first training state
        elif stamp == seen["stamp"]:
            seen["copies"] += 1

    node.create_subscription(TaskStatus, f"{ns}/klsac/task/status", on_status, record_qos())
    deadline = time.monotonic() + args.timeout
    while seen["copies"] < args.resends and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if seen["copies"] < args.resends:
        print(f"timeout: first training state {seen['stamp']}, {seen['copies']} re-sends", flush=True)
        raise SystemExit(1)
    client = node.create_client(SetParameters, f"{ns}/sim_node/set_parameters")
    if not client.wait_for_service(timeout_sec=30.0):
        raise SystemExit(1)
    fut = client.call_async(SetParameters.Request(parameters=[Parameter(
        name="program_running", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True))]))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=30.0)
    ok = fut.done() and fut.result() is not None and fut.result().results[0].successful
    print(f"program started after {seen['copies']} re-sends of the first training state: {ok}", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
