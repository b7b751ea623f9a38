"""The UR driver's I/O service as a model (pure, no ROS): what ``/io_and_status_controller/set_io``
(``ur_msgs/srv/SetIO``) accepts, the output levels it leaves, and which output drives a gripper.

The numbers are those of ``ur_msgs/srv/SetIO`` (ur_msgs 2.6.0, ``src/ur_msgs``): ``fun`` 1
``FUN_SET_DIGITAL_OUT``, 2 ``FUN_SET_FLAG``, 3 ``FUN_SET_ANALOG_OUT``, 4 ``FUN_SET_TOOL_VOLTAGE``.
Digital output ``pin`` 0-7 are the standard outputs (``PIN_DOUT0..7``), 8-15 the configurable
ones (``PIN_CONF_OUT0..7``) and 16-17 the tool connector's (``PIN_TOOL_DOUT0..1``): there is
no separate ``fun`` for tool outputs. Analog output pins are 0-1.

The Jazzy driver's ``io_and_status_controller`` (``GPIOController::setIO``) takes
``FUN_SET_DIGITAL_OUT`` for pins 0-17 (the output's level is ``state != 0``),
``FUN_SET_ANALOG_OUT`` and ``FUN_SET_TOOL_VOLTAGE``; anything else (flags, an unknown
``fun``, a pin out of range) is answered ``success: false``. :func:`check_request` refuses the
same requests and, stricter than the controller's own check, three that the robot would
refuse or misread further down: a non-finite ``state``; analog ``pin`` 2 (the controller's
bound is ``<= 2``, one past ``PIN_AOUT1``) or an analog value outside [0, 1] (RTDE takes a
fraction of the output's range); a tool voltage other than 0, 12 or 24 V.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = [
    "FUN_SET_ANALOG_OUT",
    "FUN_SET_DIGITAL_OUT",
    "FUN_SET_FLAG",
    "FUN_SET_TOOL_VOLTAGE",
    "N_ANALOG_OUT",
    "N_DIGITAL_OUT",
    "PIN_TOOL_DOUT0",
    "PIN_TOOL_DOUT1",
    "TOOL_VOLTAGES",
    "GripperIO",
    "IOBank",
    "IORequestError",
    "check_request",
    "output_name",
]

FUN_SET_DIGITAL_OUT = 1
FUN_SET_FLAG = 2
FUN_SET_ANALOG_OUT = 3
FUN_SET_TOOL_VOLTAGE = 4
PIN_TOOL_DOUT0 = 16
PIN_TOOL_DOUT1 = 17
#: Digital outputs the controller reports in ``IOStates.digital_out_states`` (standard,
#: configurable, tool).
N_DIGITAL_OUT = 18
N_ANALOG_OUT = 2
TOOL_VOLTAGES = (0, 12, 24)

_FUN_NAMES = {FUN_SET_DIGITAL_OUT: "FUN_SET_DIGITAL_OUT", FUN_SET_FLAG: "FUN_SET_FLAG",
              FUN_SET_ANALOG_OUT: "FUN_SET_ANALOG_OUT", FUN_SET_TOOL_VOLTAGE: "FUN_SET_TOOL_VOLTAGE"}


class IORequestError(ValueError):
    """A SetIO request the controller refuses (the message says why)."""


def output_name(fun: int, pin: int) -> str:
    """The SetIO constant naming an output, e.g. ``PIN_TOOL_DOUT0`` for (1, 16)."""
    if fun == FUN_SET_DIGITAL_OUT and 0 <= pin < N_DIGITAL_OUT:
        if pin < 8:
            return f"PIN_DOUT{pin}"
        return f"PIN_CONF_OUT{pin - 8}" if pin < 16 else f"PIN_TOOL_DOUT{pin - 16}"
    if fun == FUN_SET_ANALOG_OUT and 0 <= pin < N_ANALOG_OUT:
        return f"PIN_AOUT{pin}"
    if fun == FUN_SET_TOOL_VOLTAGE:
        return "tool voltage"
    return f"fun {fun} pin {pin}"


def check_request(fun: int, pin: int, state: float) -> None:
    """Refuse what the controller refuses (module docstring).

    Raises:
        IORequestError: the request would be answered ``success: false``.
    """
    fun, pin, state = int(fun), int(pin), float(state)
    if fun not in _FUN_NAMES:
        raise IORequestError(f"unknown fun {fun} (valid: " + ", ".join(f"{v} {k}" for k, v in _FUN_NAMES.items()) + ")")
    if fun == FUN_SET_FLAG:
        raise IORequestError("FUN_SET_FLAG: flags are not supported by the ROS 2 driver's io_and_status_controller")
    if not math.isfinite(state):
        raise IORequestError(f"state {state} is not finite")
    if fun == FUN_SET_DIGITAL_OUT and not 0 <= pin < N_DIGITAL_OUT:
        raise IORequestError(f"FUN_SET_DIGITAL_OUT: pin {pin} out of range 0-{N_DIGITAL_OUT - 1} "
                             "(0-7 standard, 8-15 configurable, 16-17 tool)")
    if fun == FUN_SET_ANALOG_OUT:
        if not 0 <= pin < N_ANALOG_OUT:
            raise IORequestError(f"FUN_SET_ANALOG_OUT: pin {pin} out of range 0-{N_ANALOG_OUT - 1}")
        if not 0.0 <= state <= 1.0:
            raise IORequestError(f"FUN_SET_ANALOG_OUT: state {state:g} outside [0, 1] (a fraction of the range)")
    if fun == FUN_SET_TOOL_VOLTAGE and state not in TOOL_VOLTAGES:
        raise IORequestError(f"FUN_SET_TOOL_VOLTAGE: state {state:g} V is not one of {TOOL_VOLTAGES}")


class IOBank:
    """The outputs the controller holds (what ``IOStates`` reports): all off, 0 V at start."""

    def __init__(self) -> None:
        self.digital_out = [False] * N_DIGITAL_OUT
        self.analog_out = [0.0] * N_ANALOG_OUT
        self.tool_voltage = 0

    def apply(self, fun: int, pin: int, state: float) -> None:
        """Set an output as the controller would.

        Raises:
            IORequestError: refused (see :func:`check_request`); nothing changes.
        """
        check_request(fun, pin, state)
        if fun == FUN_SET_DIGITAL_OUT:
            self.digital_out[int(pin)] = float(state) != 0.0
        elif fun == FUN_SET_ANALOG_OUT:
            self.analog_out[int(pin)] = float(state)
        else:
            self.tool_voltage = int(state)


@dataclass(frozen=True)
class GripperIO:
    """The output that drives the gripper and the ``state`` that closes it.

    Attributes:
        fun: ``FUN_SET_DIGITAL_OUT`` (1) or ``FUN_SET_ANALOG_OUT`` (3).
        pin: the output, in SetIO's numbering (default ``PIN_TOOL_DOUT0`` = 16, the tool
            connector's digital output 0, which an RG2 on the tool flange listens to).
        close_state: the ``state`` that closes the gripper; for a digital output its level
            (``!= 0`` is high). The open state is 0.0, or 1.0 when ``close_state`` is 0.

    Raises:
        ValueError: another ``fun``, or a ``pin`` / ``close_state`` the controller refuses
            (the message names the field).
    """

    fun: int = FUN_SET_DIGITAL_OUT
    pin: int = PIN_TOOL_DOUT0
    close_state: float = 1.0

    def __post_init__(self) -> None:
        if self.fun not in (FUN_SET_DIGITAL_OUT, FUN_SET_ANALOG_OUT):
            raise ValueError(f"gripper_io_fun: {self.fun} does not set an output (1 FUN_SET_DIGITAL_OUT or "
                             "3 FUN_SET_ANALOG_OUT)")
        for name, state in (("gripper_io_pin", 0.0), ("gripper_close_state", self.close_state)):
            try:
                check_request(self.fun, self.pin, state)
            except IORequestError as err:
                raise ValueError(f"{name}: {err}") from None

    @property
    def open_state(self) -> float:
        """The ``state`` that opens the gripper."""
        return 0.0 if self.close_state != 0.0 else 1.0

    def state_for(self, close: bool) -> float:
        """``close_state`` or :attr:`open_state`."""
        return float(self.close_state) if close else self.open_state

    def closed_in(self, digital_out: Mapping[int, bool], analog_out: Mapping[int, float]) -> bool | None:
        """Whether the outputs the controller reports (``IOStates``: pin -> level / value)
        hold the gripper closed; None when they do not include the gripper's output."""
        if self.fun == FUN_SET_DIGITAL_OUT:
            level = digital_out.get(self.pin)
            return None if level is None else bool(level) == (self.close_state != 0.0)
        value = analog_out.get(self.pin)
        return None if value is None else abs(float(value) - self.close_state) <= 1e-6

    def decode(self, fun: int, pin: int, state: float) -> bool | None:
        """What an accepted SetIO request asks of the gripper: True close, False open, None
        (another output)."""
        if int(fun) != self.fun or int(pin) != self.pin:
            return None
        if self.fun == FUN_SET_DIGITAL_OUT:
            return (float(state) != 0.0) == (self.close_state != 0.0)
        return abs(float(state) - self.close_state) <= 1e-6  # float32 on the wire
