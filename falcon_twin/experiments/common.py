"""Pieces the control experiments share: choosing a backend, resolving parameters."""

from __future__ import annotations

from falcon_twin.backends.base import Backend
from falcon_twin.params import FalconParams

__all__ = ["BACKENDS", "make_backend", "resolve_params", "quadrature_encoders", "with_encoders"]

BACKENDS = ("sim", "serial", "hil")


def make_backend(
    params: FalconParams,
    backend: str = "sim",
    *,
    port: str | None = None,
    control_period: float = 1e-3,
    **kwargs,
) -> Backend:
    """A closed backend of kind ``backend``: ``"sim"`` (MuJoCo, :mod:`falcon_twin.backends.sim`),
    ``"serial"`` (the Arduino prototype on ``port``, :mod:`falcon_twin.backends.serial`) or
    ``"hil"`` (the real firmware under simavr driving the MuJoCo plant in lockstep,
    :mod:`falcon_twin.backends.hil`; ``control_period`` a whole number of milliseconds).
    Extra keywords go to the backend's constructor. Over USB serial a PC-in-the-loop cycle tops
    out near 250 Hz (NOTES): pass a ``control_period`` of 4 ms or more for ``"serial"``."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "sim":
        from falcon_twin.backends.sim import SimBackend

        return SimBackend(params, control_period=control_period, **kwargs)
    if backend == "hil":
        from falcon_twin.backends.hil import HilBackend

        kwargs.setdefault("mode", "pwm")
        return HilBackend(params, control_period=control_period, **kwargs)
    if port is None:
        raise ValueError("backend 'serial' needs a port (for example --port /dev/ttyACM0)")
    from falcon_twin.backends.serial import SerialBackend

    # The controllers here write PWM duties; the board runs in its PWM pass-through mode.
    kwargs.setdefault("mode", "pwm")
    return SerialBackend(port, params, control_period=control_period, **kwargs)


def resolve_params(preset: str | None, params_file: str | None) -> FalconParams | None:
    """``--params FILE`` wins over ``--preset NAME``; None when neither is given."""
    if params_file:
        return FalconParams.load(params_file)
    if preset:
        return FalconParams.preset(preset)
    return None


def quadrature_encoders(params: FalconParams) -> FalconParams:
    """``params`` with the encoder wheels read in quadrature: 1280 counts per motor turn, as
    on the Falcon's own board (NOTES). The thesis prototype's single-channel reading (thesis
    5.4) cannot hold the arm against gravity in closed loop: while it sags against the
    commanded direction every edge is counted the wrong way and the estimate runs off."""
    return params.replace(encoder_counts_per_turn=1280, encoder_quadrature=True)


def with_encoders(params: FalconParams, encoders: str) -> FalconParams:
    """``"quadrature"`` (:func:`quadrature_encoders`) or ``"preset"`` (as given)."""
    if encoders == "quadrature":
        return quadrature_encoders(params)
    if encoders == "preset":
        return params
    raise ValueError(f"encoders must be 'quadrature' or 'preset', got {encoders!r}")
