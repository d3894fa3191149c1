"""Backends: the simulator and the hardware behind one interface (:class:`Backend`)."""

from falcon_twin.backends.base import (
    Backend,
    BackendError,
    Command,
    CommandMode,
    NotConnectedError,
    State,
)

__all__ = ["Backend", "BackendError", "Command", "CommandMode", "NotConnectedError", "State"]
