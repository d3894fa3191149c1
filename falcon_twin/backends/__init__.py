"""Backends: the simulator and the hardware behind one interface (:class:`Backend`)."""

from falcon_twin.backends.base import (
    Backend,
    BackendError,
    Command,
    CommandMode,
    NotConnectedError,
    State,
)
from falcon_twin.backends.serial import LinkLostError, SerialBackend

__all__ = ["Backend", "BackendError", "Command", "CommandMode", "NotConnectedError", "State",
           "SerialBackend", "LinkLostError"]
