"""Hardware in the loop, co-simulated: the real firmware under simavr drives the MuJoCo plant.

:class:`CoSimulation` runs ``falcon_cosim`` (``firmware/sim/falcon_cosim.c``, built into the
build folder of :mod:`falcon_twin.resources`, ``firmware/build`` in a checkout):
the firmware ELF on an emulated ATmega328P, in lockstep with the generated MuJoCo model of
the robot. Emulated AVR time and MuJoCo time advance together in fixed slices (default 1 ms)
over a pipe:

1. the plant steps MuJoCo through the slice with the PWM duties the MCU's timer registers and
   direction pins held at the end of the previous slice (ctrl = duty; the model's actuators
   are the DC motor law of :mod:`falcon_twin.motor`), which gives the joint angles at the
   slice's end;
2. the host runs the MCU through the same slice while the encoder pins follow the joint
   angles, interpolated linearly across the slice (edges at the right emulated cycle), and
   the homing-sensor pins switch where the joint angle crosses its home angle; it returns the
   duties now in the registers and the bytes the UART sent.

So a duty written by the firmware reaches the plant at the next slice boundary (0 to 1 slice
later). The serial link is the UART itself: bytes a host writes enter the MCU's receive
queue, optionally ``link_delay`` seconds later (emulated time; the USB-serial latency of a
real Uno, NOTES), and the MCU's bytes come back in the same exchange.

:class:`LockstepTransport` is that link with a pyserial-like face (``read``, ``write``,
``in_waiting``, ``timeout``), where waiting for bytes advances the co-simulation, and
:class:`HilBackend` is the project's :class:`~falcon_twin.backends.serial.SerialBackend` over
it, on the emulated clock: the real firmware, protocol and serial backend controlling the
digital twin, deterministic and faster than real time. Its states add the plant's ground
truth (``true_theta1``, ``true_theta1_dot``, ``platform_xyz``).

The plant may differ from what the controller believes (``plant_params``): that is how a
"real" robot with other damping or friction is made for system identification.
"""

from __future__ import annotations

import dataclasses
import math
import os
import struct
import subprocess
import time
import tty
from collections import deque
from pathlib import Path

import mujoco
import numpy as np

from falcon_twin import resources
from falcon_twin.backends.emulator import (
    encoder_of,
    encoder_slots,
    ensure_built,
    firmware_elf,
)
from falcon_twin.backends.serial import SerialBackend
from falcon_twin.model import home_pose
from falcon_twin.params import FalconParams
from falcon_twin.plant import DivergenceError, Plant

__all__ = ["CoSimulation", "CoSimulationError", "LockstepTransport", "HilBackend",
           "build_cosim", "F_CPU", "serve_pty"]

F_CPU = 16_000_000
# COSIM_BINARY (the built host) and COSIM_MAKEFILE (its rule) are looked up when read
# (falcon_twin.resources), not at import (so not in __all__).
_PATHS = {
    "COSIM_BINARY": lambda: resources.firmware_build_dir() / "falcon_cosim",
    "COSIM_MAKEFILE": lambda: resources.firmware_dir() / "sim" / "cosim.mk",
}


def __getattr__(name: str):
    if name in _PATHS:
        return _PATHS[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

_REQ = struct.Struct("<BI3dI")
_REP = struct.Struct("<Q3dII")
_STEP, _RESET, _QUIT = 1, 2, 3


class CoSimulationError(RuntimeError):
    """The co-simulation host could not be built, started, or stopped answering."""


def build_cosim() -> Path:
    """Builds the firmware (:func:`~falcon_twin.backends.emulator.ensure_built`) and
    ``falcon_cosim`` into :func:`~falcon_twin.resources.firmware_build_dir`; returns the
    host's path. A no-op when nothing changed."""
    ensure_built()
    source, build_dir = resources.firmware_dir(), resources.firmware_build_dir()
    binary = build_dir / "falcon_cosim"
    makefile = source / "sim" / "cosim.mk"
    args = ["make", "-s", "-f", str(makefile)]
    if build_dir != source / "build":  # cosim.mk's default is the firmware's build/
        args.append(f"BUILD={build_dir}")
    proc = subprocess.run(args, capture_output=True, text=True, cwd=source)
    if proc.returncode != 0 or not binary.exists():
        raise CoSimulationError(f"building {binary} failed:\n{proc.stdout}{proc.stderr}")
    return binary


def default_home_angles(params: FalconParams, offset: float = 0.15) -> np.ndarray:
    """Joint angles (3,) rad where the homing sensors switch on: ``offset`` below the model's
    home pose (the firmware homes toward negative angles)."""
    return home_pose(params).theta1 - offset


class CoSimulation:
    """The lockstep pair (emulated MCU, MuJoCo plant); see the module docstring.

    Parameters
    ----------
    params : the plant (geometry, masses, drive: damping, friction, rotor inertia).
    baudrate : firmware build (1,000,000 or 115200).
    time_slice : seconds per lockstep exchange; a whole number of MuJoCo ``timestep``.
    timestep : MuJoCo step (s).
    link_delay : seconds between a host writing a byte and the MCU receiving it.
    home_angles : joint angles (3,) rad of the homing sensors' switching points.
    mass_model : of the plant, see :func:`falcon_twin.model.build`.
    build : build the firmware and the host first (make; a no-op when up to date).
    pin_update : s between updates of the homing pins inside a slice (and of the UART
        receive feed); encoder edges (channels A and B) switch at their own cycle.
    encoder : firmware build, ``"single"`` or ``"quadrature"``; None takes it from
        ``params.encoder_quadrature``. The disk's slots come from ``params``
        (:func:`~falcon_twin.backends.emulator.encoder_slots`).
    """

    def __init__(self, params: FalconParams, *, baudrate: int = 1_000_000,
                 time_slice: float = 0.001, timestep: float = 0.001, link_delay: float = 0.0,
                 home_angles=None, mass_model: str = "realistic", build: bool = True,
                 pin_update: float = 16e-6, encoder: str | None = None) -> None:
        ratio = time_slice / timestep
        if not time_slice > 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"time_slice ({time_slice!r} s) must be a positive whole multiple of "
                             f"the timestep ({timestep!r} s)")
        if not (math.isfinite(link_delay) and link_delay >= 0):
            raise ValueError(f"link_delay must be a non-negative number of s, got {link_delay!r}")
        self.params = params
        self.slice = float(time_slice)
        self.timestep = float(timestep)
        self.substeps = int(round(ratio))
        self.link_delay = float(link_delay)
        self.cycles = int(round(self.slice * F_CPU))
        if not 0 < pin_update <= self.slice:
            raise ValueError(f"pin_update must be in (0, slice] s, got {pin_update!r}")
        self.pin_cycles = max(1, int(round(pin_update * F_CPU)))
        self.home_angles = (default_home_angles(params) if home_angles is None
                            else np.asarray(home_angles, dtype=float))
        if self.home_angles.shape != (3,) or not np.all(np.isfinite(self.home_angles)):
            raise ValueError(f"home_angles must be three finite angles, got {home_angles!r}")
        self.encoder = encoder_of(params) if encoder is None else encoder
        self.elf = firmware_elf(baudrate, encoder=self.encoder)
        self.slots = encoder_slots(params)
        self.mass_model = mass_model
        self._build = build
        self._proc: subprocess.Popen | None = None
        #: the MuJoCo side, the plant core (the MCU's pins give the duty as applied, so its
        #: PWM stage is ideal; the host counts the encoder edges itself)
        self.plant: Plant | None = None
        self.duty = np.zeros(3)
        self.cycle = 0
        self.rx = bytearray()  # bytes from the MCU not read yet
        self._tx: deque[tuple[float, bytes]] = deque()  # (due time, bytes) to the MCU
        self.slices = 0
        #: per slice when ``record``: (time at its start, duty applied through it (3,),
        #: joint angles (3,) at its end)
        self.history: list[tuple[float, np.ndarray, np.ndarray]] = []
        #: the link when ``record``: (emulated time a host wrote, bytes) and (emulated time
        #: at the end of the slice in which the MCU sent them, bytes)
        #: (:func:`falcon_twin.twin.delay.pipeline_reference` reads them with ``history``)
        self.sent: list[tuple[float, bytes]] = []
        self.received: list[tuple[float, bytes]] = []
        self.record = False

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> CoSimulation:
        if self.running:
            return self
        if self._build:
            build_cosim()
        binary = resources.firmware_build_dir() / "falcon_cosim"
        if not binary.exists() or not self.elf.exists():
            raise CoSimulationError(f"{binary} or {self.elf} is missing: build them with "
                                    f"build_cosim()")
        self.plant = Plant(self.params, mass_model=self.mass_model, timestep=self.timestep,
                           encoder="quadrature", pwm="ideal")
        theta0 = self.theta1
        args = [str(binary), str(self.elf),
                "--slots", str(self.slots),
                "--ratio", repr(self.params.cable_ratio),
                "--home-angle", ",".join(repr(float(a)) for a in self.home_angles),
                "--theta0", ",".join(repr(float(a)) for a in theta0),
                "--sub-cycles", str(self.pin_cycles)]
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, bufsize=0)
        self.duty = np.zeros(3)
        self.cycle = 0
        self.rx.clear()
        self._tx.clear()
        self.slices = 0
        return self

    def stop(self) -> None:
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            try:
                proc.stdin.write(_REQ.pack(_QUIT, 0, 0.0, 0.0, 0.0, 0))
                proc.stdin.flush()
                proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                proc.kill()
                proc.wait()
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            try:
                stream.close()
            except OSError:
                pass
        self._proc = None

    def __enter__(self) -> CoSimulation:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- plant ----------------------------------------------------------------------------
    @property
    def model(self) -> mujoco.MjModel | None:
        return None if self.plant is None else self.plant.model

    @property
    def data(self) -> mujoco.MjData | None:
        return None if self.plant is None else self.plant.data

    @property
    def index(self):
        return self.plant.index

    @property
    def time(self) -> float:
        """Emulated seconds since the MCU started (= MuJoCo time)."""
        return self.cycle / F_CPU

    @property
    def theta1(self) -> np.ndarray:
        return self.data.qpos[self.index.motor_qpos].copy()

    @property
    def theta1_dot(self) -> np.ndarray:
        return self.data.qvel[self.index.motor_dof].copy()

    @property
    def platform_xyz(self) -> np.ndarray:
        q = self.index.platform_qpos
        return self.data.qpos[q:q + 3].copy()

    def apply_force(self, force, torque=None) -> None:
        """An external force (3,) N (and torque (3,) N m) on the plant's platform, at its
        origin, base frame: ``xfrc_applied`` of the platform body, as
        :meth:`~falcon_twin.backends.sim.SimBackend.apply_force` (a hand pushing the robot;
        the firmware only sees its effect on the encoders). Stays until changed."""
        if self.plant is None:
            raise CoSimulationError("the co-simulation is not started")
        self.plant.apply_force(force, torque)

    # -- link -----------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        """Queue bytes for the MCU; they arrive ``link_delay`` s (emulated) from now."""
        if data:
            self._tx.append((self.time + self.link_delay, bytes(data)))
            if self.record:
                self.sent.append((self.time, bytes(data)))

    def _due(self) -> bytes:
        out = bytearray()
        now = self.time + 1e-12
        while self._tx and self._tx[0][0] <= now:
            out += self._tx.popleft()[1]
        return bytes(out)

    def _exchange(self, kind: int, theta, payload: bytes) -> None:
        if not self.running:
            raise CoSimulationError("the co-simulation host is not running"
                                    + self._stderr_tail())
        try:
            self._proc.stdin.write(_REQ.pack(kind, self.cycles if kind == _STEP else 0,
                                             *theta, len(payload)) + payload)
            head = self._read_exact(_REP.size)
            cycle, d0, d1, d2, status, n = _REP.unpack(head)
            data = self._read_exact(n) if n else b""
        except (OSError, ValueError) as exc:
            raise CoSimulationError(f"the co-simulation host failed: {exc}"
                                    + self._stderr_tail()) from exc
        if status & 1:
            raise CoSimulationError("the firmware stopped in the emulator"
                                    + self._stderr_tail())
        self.cycle = cycle
        self.duty = np.array([d0, d1, d2])
        self.rx += data
        if self.record and data:
            self.received.append((self.time, data))

    def _read_exact(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            chunk = self._proc.stdout.read(n - len(buf))
            if not chunk:
                raise OSError("end of stream")
            buf += chunk
        return bytes(buf)

    def _stderr_tail(self) -> str:
        if self._proc is not None and self._proc.poll() is not None:
            return ": " + self._proc.stderr.read().decode(errors="replace").strip()[-500:]
        return ""

    def step(self) -> None:
        """Advance one slice (see the module docstring)."""
        self.plant.write(self.duty)
        try:
            self.plant.step(self.substeps)
        except DivergenceError as exc:
            raise CoSimulationError(f"the plant diverged: {exc}") from None
        if self.record:
            self.history.append((self.time, self.duty.copy(), self.theta1))
        self._exchange(_STEP, self.theta1, self._due())
        self.slices += 1

    def reset_mcu(self) -> None:
        """Reset the MCU (an Uno resets when its port opens); the plant keeps its state."""
        self._exchange(_RESET, self.theta1, b"")


class LockstepTransport:
    """The co-simulated serial link with the pyserial interface :class:`SerialBackend` uses;
    waiting for bytes (``read`` with a ``timeout`` in emulated seconds) advances the
    co-simulation."""

    def __init__(self, cosim: CoSimulation) -> None:
        self.cosim = cosim
        self.timeout: float | None = 0.01

    @property
    def in_waiting(self) -> int:
        return len(self.cosim.rx)

    def read(self, size: int = 1) -> bytes:
        c = self.cosim
        deadline = None if self.timeout is None else c.time + self.timeout
        while len(c.rx) < size and (deadline is None or c.time < deadline - 1e-12):
            c.step()
        n = min(size, len(c.rx))
        out = bytes(c.rx[:n])
        del c.rx[:n]
        return out

    def write(self, data: bytes) -> int:
        self.cosim.write(data)
        return len(data)

    def reset_input_buffer(self) -> None:
        self.cosim.rx.clear()

    def flush(self) -> None:
        pass


class HilBackend(SerialBackend):
    """:class:`SerialBackend` over the lockstep co-simulation (see the module docstring).

    Parameters
    ----------
    params : what the controller believes about the robot (counts per radian, limits).
    plant_params : the co-simulated robot (default ``params``).
    link_delay : s from the PC writing a byte to the MCU receiving it (emulated).
    time_slice, timestep, mass_model : of the co-simulation (:class:`CoSimulation`).
    home_offset : homing sensors this far (rad) below the model's home pose.
    encoder : firmware build to run, ``"single"`` or ``"quadrature"``; None (default) picks
        the one ``params`` describe (``encoder_quadrature``). Forcing the other makes the
        handshake fail with :class:`~falcon_twin.backends.serial.EncoderMismatchError`.
    **kwargs : :class:`SerialBackend` options (mode, control_period, watchdog, gains, ...).
    """

    def __init__(self, params: FalconParams | None = None, *,
                 plant_params: FalconParams | None = None, link_delay: float = 0.0,
                 time_slice: float = 0.001, timestep: float = 0.001, mass_model: str = "realistic",
                 home_offset: float = 0.15, baudrate: int = 1_000_000, build: bool = True,
                 encoder: str | None = None, **kwargs) -> None:
        params = params if params is not None else FalconParams()
        plant = plant_params if plant_params is not None else params
        home = default_home_angles(params, home_offset)
        self.cosim = CoSimulation(plant, baudrate=baudrate, time_slice=time_slice,
                                  timestep=timestep,
                                  link_delay=link_delay, home_angles=home,
                                  mass_model=mass_model, build=build,
                                  encoder=encoder_of(params) if encoder is None else encoder)
        for key in ("port", "transport", "clock", "home_theta1"):
            if key in kwargs:
                raise ValueError(f"HilBackend sets {key!r} itself")
        kwargs.setdefault("hello_timeout", 5.0)
        super().__init__(None, params, baudrate=baudrate,
                         transport=LockstepTransport(self.cosim),
                         clock=lambda: self.cosim.time, home_theta1=home, **kwargs)
        self.port = "co-simulation"

    def _open(self) -> None:
        self.cosim.start()
        try:
            super()._open()
        except BaseException:
            self.cosim.stop()
            raise

    def _close(self) -> None:
        try:
            super()._close()
        finally:
            self.cosim.stop()

    def apply_force(self, force, torque=None) -> None:
        """The plant's external force on the platform (:meth:`CoSimulation.apply_force`):
        the simulated operator's hand, as on the simulator backend."""
        self.cosim.apply_force(force, torque)

    def _state(self):
        s = super()._state()
        c = self.cosim
        return dataclasses.replace(
            s, true_theta1=c.theta1, true_theta1_dot=c.theta1_dot,
            platform_xyz=c.platform_xyz,
            extra={**s.extra, "plant_duty": c.duty.copy(), "slices": c.slices,
                   "host_time": c.time})  # emulated s when the host read this frame


def serve_pty(cosim: CoSimulation, *, speed: float = 1.0, duration: float | None = None,
              on_ready=None) -> None:
    """Runs ``cosim`` behind a pseudo-terminal until ``duration`` emulated seconds (None:
    until interrupted): any serial client (``SerialBackend(port=...)``, a terminal) talks to
    the firmware on it. ``speed`` 1.0 paces emulated time to the wall clock, 0 runs free.
    ``on_ready(path)`` is called with the pty's path once it exists."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    path = os.ttyname(slave)
    cosim.start()
    try:
        if on_ready is not None:
            on_ready(path)
        wall0, emu0 = time.monotonic(), cosim.time
        while duration is None or cosim.time < duration:
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                data = b""
            cosim.write(data)
            cosim.step()
            if cosim.rx:
                try:
                    os.write(master, bytes(cosim.rx))
                except BlockingIOError:
                    pass  # nobody reads: drop, like a cable
                cosim.rx.clear()
            if speed > 0:
                ahead = (cosim.time - emu0) / speed - (time.monotonic() - wall0)
                if ahead > 0.002:
                    time.sleep(ahead)
                elif ahead < -0.2:  # fell behind: re-anchor instead of racing
                    wall0, emu0 = time.monotonic(), cosim.time
    finally:
        cosim.stop()
        os.close(master)
        os.close(slave)
