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
from falcon_twin.backends.sim import SimBackend

__all__ = ["Backend", "BackendError", "Command", "CommandMode", "NotConnectedError", "State",
           "SimBackend", "SerialBackend", "LinkLostError"]
