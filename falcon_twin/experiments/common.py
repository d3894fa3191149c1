"""Pieces the control experiments share: choosing a backend, resolving parameters, what the
encoders really were, and whether a run succeeded."""

from __future__ import annotations

import numpy as np

from falcon_twin.backends.base import Backend
from falcon_twin.backends.sim import SimBackend
from falcon_twin.encoder import QuadratureEncoder, SingleChannelEncoder
from falcon_twin.params import FalconParams

__all__ = ["BACKENDS", "make_backend", "quadrature_encoders", "with_encoders",
           "encoder_mode", "failed", "run_outcome", "ESTIMATE_LOST", "DIVERGED"]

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
        return SimBackend(params, control_period=control_period, **kwargs)
    if backend == "hil":
        from falcon_twin.backends.hil import HilBackend  # deferred: pyserial, the emulator

        kwargs.setdefault("mode", "pwm")
        return HilBackend(params, control_period=control_period, **kwargs)
    if port is None:
        raise ValueError("backend 'serial' needs a port (for example --port /dev/ttyACM0)")
    from falcon_twin.backends.serial import SerialBackend  # deferred: pyserial

    # The controllers here write PWM duties; the board runs in its PWM pass-through mode.
    kwargs.setdefault("mode", "pwm")
    return SerialBackend(port, params, control_period=control_period, **kwargs)


def quadrature_encoders(params: FalconParams) -> FalconParams:
    """``params`` with the encoder wheels read in quadrature: 1280 counts per motor turn, as
    on the Falcon's own board (NOTES). The thesis prototype's single-channel reading (thesis
    5.4) cannot hold the arm against gravity in closed loop: while it sags against the
    commanded direction every edge is counted the wrong way and the estimate runs off."""
    return params.replace(encoder_counts_per_turn=1280, encoder_quadrature=True)


def with_encoders(params: FalconParams, encoders: str, backend: str = "sim") -> FalconParams:
    """``"quadrature"`` (:func:`quadrature_encoders`) or ``"preset"`` (as given). On the board
    (``backend`` ``"serial"`` or ``"hil"``) the encoder fields are those of the firmware build
    (:func:`falcon_twin.backends.emulator.board_params`: quadrature x2, 640 counts per motor
    turn; single, 320), which the backends check against the board's HELLO."""
    if encoders not in ("quadrature", "preset"):
        raise ValueError(f"encoders must be 'quadrature' or 'preset', got {encoders!r}")
    if backend in ("serial", "hil"):
        from falcon_twin.backends.emulator import board_params  # deferred: pyserial

        quad = encoders == "quadrature" or params.encoder_quadrature
        return board_params(params, "quadrature" if quad else "single")
    return quadrature_encoders(params) if encoders == "quadrature" else params


def encoder_mode(backend: Backend) -> str:
    """How the encoders were really read on ``backend``, for the metrics: on the board
    (serial, hil) what its HELLO reported (``board_encoder``), on the simulator the encoder
    model it ran; never the parameter file's setting, which may disagree with both.
    ``"not reported"`` for a board whose firmware does not say."""
    board = getattr(backend, "board_encoder", None)
    if board is not None:
        return str(board)
    hello = getattr(backend, "hello", None)
    for name in ("encoder_mode", "encoder"):
        value = getattr(hello, name, None)
        if value is not None:
            return str(value)
    model = getattr(backend, "_encoder", None)  # SimBackend's encoder model
    if isinstance(model, QuadratureEncoder):
        return "quadrature"
    if isinstance(model, SingleChannelEncoder):
        return "single"
    return "not reported"


#: m: an estimate this far from the plant's true position is lost (simulator, co-simulation)
ESTIMATE_LOST = 0.005
#: m: a tracking error this large (measured by the estimate, after the lead-in) is a run
#: that diverged, e-stop or not
DIVERGED = 0.020


def failed(reason: str, time: float | None = None, **details) -> dict:
    """The record of a failed run: ``{"status": "failed", "reason", "time_s", ...}``;
    ``time_s`` from the start of the run (None when unknown)."""
    return {"status": "failed", "reason": reason,
            "time_s": None if time is None else float(time), **details}


def run_outcome(log, safety=None, *, after: float = 0.0, estimate_limit: float = ESTIMATE_LOST,
                divergence_limit: float | None = DIVERGED) -> dict:
    """``{"status": "ok"}`` or :func:`failed` for one run of :func:`falcon_twin.control.run`
    (``log``, a ``RunData``): in this order, an emergency stop of ``safety``; a non-finite
    estimate; an estimate farther than ``estimate_limit`` (m) from the plant's truth (where the
    backend has one); a tracking error of the estimate beyond ``divergence_limit`` (m) after
    ``after`` s (None: not checked). Times in s from the start of the run."""
    t = log["time"] - log["time"][0]
    details: dict = {}
    if "x_est" in log and "platform_xyz" in log:
        err = np.linalg.norm(log["x_est"] - log["platform_xyz"], axis=-1)
        details["max_estimate_error_mm"] = float(np.nanmax(err) * 1e3)
    if "x_est" in log and "x_ref" in log:
        dev = np.linalg.norm(log["x_est"] - log["x_ref"], axis=-1)
        details["max_deviation_mm"] = float(np.nanmax(dev) * 1e3)
    if safety is not None and safety.estopped:
        when = (log.stopped_at - log["time"][0]) if log.stopped_at is not None else None
        return failed(f"emergency stop: {safety.estop_reason}", when, **details)
    if "x_est" in log:
        bad = ~np.all(np.isfinite(log["x_est"]), axis=-1)
        if bad.any():
            return failed("the position estimate became non-finite (forward geometry failed)",
                          t[np.argmax(bad)], **details)
        if "platform_xyz" in log:
            err = np.linalg.norm(log["x_est"] - log["platform_xyz"], axis=-1)
            if np.any(err > estimate_limit):
                k = int(np.argmax(err > estimate_limit))
                return failed(f"estimate lost: {err[k] * 1e3:.1f} mm off the plant's true "
                              f"position (limit {estimate_limit * 1e3:.1f} mm)", t[k], **details)
        if divergence_limit is not None and "x_ref" in log:
            dev = np.linalg.norm(log["x_est"] - log["x_ref"], axis=-1)
            over = (dev > divergence_limit) & (t >= after)
            if over.any():
                k = int(np.argmax(over))
                return failed(f"diverged: {dev[k] * 1e3:.1f} mm from the reference (limit "
                              f"{divergence_limit * 1e3:.0f} mm)", t[k], **details)
    return {"status": "ok", **details}
