"""The emulated board: the real firmware ELF in simavr, behind a pseudo-terminal.

:class:`EmulatedBoard` starts ``firmware/build/falcon_sim`` (the project's simavr host, see
``firmware/README.md``) on the firmware built for a baud rate, with the plant parameters taken
from a :class:`~falcon_twin.params.FalconParams`, and exposes its pseudo-terminal as
:attr:`EmulatedBoard.port` for :class:`~falcon_twin.backends.serial.SerialBackend`. Its
:meth:`~EmulatedBoard.state` is the plant's ground truth in emulated (firmware) time: joint
angles and speeds, true encoder edges, applied duties, the time of the last byte the board
received and of the moment all motors stopped.

The plant integrates each motor alone (the averaged model of :mod:`falcon_twin.motor`, rotor
plus the leg's lumped inertia reflected through the cable, no gravity, no coupling).
"""

from __future__ import annotations

import fcntl
import json
import math
import select
import subprocess
from pathlib import Path

from falcon_twin.params import FalconParams

__all__ = [
    "EmulatedBoard", "EmulatorError", "FIRMWARE_DIR", "ensure_built", "firmware_elf", "run_make",
]

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
BUILD_DIR = FIRMWARE_DIR / "build"
SIM_BINARY = BUILD_DIR / "falcon_sim"
BUILD_SCRIPT = FIRMWARE_DIR.parent / "scripts" / "build-firmware.sh"
BAUDRATES = (115200, 1_000_000)


class EmulatorError(RuntimeError):
    """The emulator could not be built, started or queried."""


def firmware_elf(baudrate: int, test_hooks: bool = False) -> Path:
    """Path of the firmware ELF built for ``baudrate`` (see ``firmware/Makefile``);
    ``test_hooks``: the test build (1 Mbaud only), which also understands HANG_FOR_TEST."""
    if baudrate not in BAUDRATES:
        raise ValueError(
            f"baudrate must be one of {BAUDRATES} for the built firmware, got {baudrate!r}")
    if test_hooks:
        if baudrate != 1_000_000:
            raise ValueError(f"the test build runs at 1000000 baud, got {baudrate!r}")
        return BUILD_DIR / "falcon_fw_test.elf"
    name = "falcon_fw.elf" if baudrate == 1_000_000 else f"falcon_fw_{baudrate}.elf"
    return BUILD_DIR / name


def ensure_built() -> None:
    """Runs ``scripts/build-firmware.sh`` (make: a no-op when nothing changed)."""
    proc = subprocess.run(["bash", str(BUILD_SCRIPT)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise EmulatorError(
            f"building the firmware and emulator failed (exit {proc.returncode}):\n"
            f"{proc.stdout}\n{proc.stderr}")


def run_make(*targets: str, **variables) -> subprocess.CompletedProcess:
    """``make -s -C firmware TARGETS VAR=value...`` under the build lock that
    ``scripts/build-firmware.sh`` also takes (several test runs may share the tree)."""
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    args = ["make", "-s", "-C", str(FIRMWARE_DIR), *targets]
    args += [f"{k}={v}" for k, v in variables.items()]
    with open(BUILD_DIR / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return subprocess.run(args, capture_output=True, text=True)


def plant_arguments(params: FalconParams) -> list[str]:
    """Command-line plant options of ``falcon_sim`` for ``params`` (motor-shaft values)."""
    # lumped leg inertia at the joint: crank a^2 m_a/3, rods a^2 m_b, a third of the platform
    # (diagonal of M with J ~ a I, ERRATA dynamics), reflected by 1/ratio^2 to the motor.
    leg = params.a**2 * (params.m_a / 3.0 + params.m_b + params.m_p / 3.0)
    inertia = params.I_m + leg / params.cable_ratio**2
    return [
        "--supply", repr(params.supply_voltage), "--kt", repr(params.k_t),
        "--R", repr(params.R_m), "--imax", repr(params.i_max), "--J", repr(inertia),
        "--damping", repr(params.c_d), "--coulomb", repr(params.coulomb_friction),
        "--slots", str(params.encoder_counts_per_turn), "--ratio", repr(params.cable_ratio),
    ]


class EmulatedBoard:
    """A running ``falcon_sim``; a context manager. ``speed`` 1.0 is real time, 0 free-running.

    ``theta0`` are the initial joint angles (rad); the homing sensors are active at angles
    at or below ``home_angle`` (rad). ``reset_on_open``: the MCU resets whenever a program
    opens the port, like a real Uno (DTR auto-reset).
    """

    def __init__(self, params: FalconParams | None = None, *, baudrate: int = 1_000_000,
                 speed: float = 1.0, theta0=(0.3, 0.2, 0.4), home_angle: float = 0.0,
                 build: bool = True, test_hooks: bool = False,
                 reset_on_open: bool = False) -> None:
        self.params = params if params is not None else FalconParams()
        self.baudrate = baudrate
        elf = firmware_elf(baudrate, test_hooks)
        if build:
            ensure_built()
        if not elf.exists() or not SIM_BINARY.exists():
            raise EmulatorError(f"{elf} or {SIM_BINARY} is missing: run scripts/build-firmware.sh")
        theta0 = [float(t) for t in theta0]
        if len(theta0) != 3 or not all(math.isfinite(t) for t in theta0):
            raise ValueError(f"theta0 must be three finite angles, got {theta0!r}")
        args = [str(SIM_BINARY), str(elf), "--speed", repr(float(speed)),
                "--theta0", ",".join(repr(t) for t in theta0),
                "--home-angle", repr(float(home_angle)),
                "--reset-on-open", "1" if reset_on_open else "0", *plant_arguments(self.params)]
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, bufsize=1)
        line = self._readline(10.0)
        if not line.startswith("PTY "):
            self.close()
            raise EmulatorError(f"falcon_sim did not report its pty, got {line!r}")
        self.port = line.split()[1]

    def _readline(self, timeout: float) -> str:
        ready, _, _ = select.select([self._proc.stdout], [], [], timeout)
        if not ready:
            raise EmulatorError(f"falcon_sim did not answer within {timeout} s")
        line = self._proc.stdout.readline()
        if not line:
            err = self._proc.stderr.read() if self._proc.poll() is not None else ""
            raise EmulatorError(f"falcon_sim exited: {err.strip()}")
        return line.strip()

    def _command(self, cmd: str) -> dict:
        if self._proc.poll() is not None:
            raise EmulatorError(f"falcon_sim is not running (exit {self._proc.returncode})")
        self._proc.stdin.write(cmd + "\n")
        self._proc.stdin.flush()
        reply = json.loads(self._readline(10.0))
        if reply.get("ok") is False:
            raise EmulatorError(f"falcon_sim: {reply.get('error')}")
        return reply

    def state(self) -> dict:
        """Plant ground truth; times are emulated seconds (see the module docstring)."""
        return self._command("state")

    def link(self, up: bool) -> dict:
        """Cut (``False``) or restore the serial line, both directions, like a cable."""
        return self._command(f"link {1 if up else 0}")

    def reset(self) -> dict:
        """Reset the MCU (what opening the port does to a real Uno); the plant keeps moving."""
        return self._command("reset")

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._proc.stdin.write("quit\n")
                self._proc.stdin.flush()
                self._proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self._proc.kill()
                self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            try:
                stream.close()
            except OSError:
                pass

    def __enter__(self) -> EmulatedBoard:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
