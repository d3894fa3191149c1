"""The emulated board: the real firmware ELF in simavr, behind a pseudo-terminal.

:class:`EmulatedBoard` starts ``falcon_sim`` (the project's simavr host, see
``firmware/README.md``; built from the firmware sources into the build folder that
:mod:`falcon_twin.resources` names, ``firmware/build`` in a checkout) on the firmware built for
a baud rate, with the plant parameters taken
from a :class:`~falcon_twin.params.FalconParams`, and exposes its pseudo-terminal as
:attr:`EmulatedBoard.port` for :class:`~falcon_twin.backends.serial.SerialBackend`. Its
:meth:`~EmulatedBoard.state` is the plant's ground truth in emulated (firmware) time: joint
angles and speeds, true encoder edges, applied duties, the time of the last byte the board
received and of the moment all motors stopped.

The plant integrates each motor alone (the averaged model of :mod:`falcon_twin.motor`, rotor
plus the leg's lumped inertia reflected through the cable, no gravity, no coupling; an external
joint torque per leg can be applied with :meth:`EmulatedBoard.load`).

The board runs at real time (``speed`` 1): like a real board, it trips its link watchdog when
the PC goes quiet for longer, a PC descheduled by a loaded machine included. With
``host_lead`` it waits for the PC instead: emulated time stands still while a byte it sent has
waited unread for longer than ``host_lead`` (emulated seconds), so a stalled PC cannot trip
the watchdog, and a PC that keeps reading sees it exactly as at real time. :data:`HOST_LEAD`
is the value the tests use where the PC's own timing is not what they test.

Two encoder builds of the firmware (``firmware/Makefile`` ``ENCODER=``): ``"single"`` (the
thesis prototype: one channel, rising edges, 320 counts per motor turn, direction latched from
the command) and ``"quadrature"`` (channel B on D10-D12, x2 decoding: 640 counts per motor
turn). :func:`firmware_elf` names the ELF of each; :func:`board_params` gives the
:class:`~falcon_twin.params.FalconParams` encoder fields that match a build. Both emulator
hosts drive channel B (a quarter slot pitch after A) in either build.
"""

from __future__ import annotations

import fcntl
import json
import math
import select
import shutil
import subprocess
from pathlib import Path

import numpy as np

from falcon_twin import resources
from falcon_twin.backends.base import Command
from falcon_twin.backends.serial import LinkLostError, SerialBackend
from falcon_twin.params import FalconParams

__all__ = [
    "EmulatedBoard", "EmulatorError", "ENCODERS", "FIRMWARE_COUNTS_PER_TURN", "HOST_LEAD",
    "SLOTS_PER_TURN", "board_params", "edge_rate_sweep", "encoder_of", "encoder_slots",
    "ensure_built", "firmware_elf", "run_make",
]

#: Debian packages that build the firmware and the emulator host (scripts/system-deps.sh)
TOOLCHAIN_PACKAGES = "gcc-avr binutils-avr avr-libc arduino-core-avr simavr libsimavr-dev make"
# FIRMWARE_DIR (the sources), BUILD_DIR (what make writes) and SIM_BINARY are looked up when
# read (falcon_twin.resources: shipped copy, checkout or $FALCON_TWIN_FIRMWARE), not at import;
# not in __all__, so that a star import does not search for them.
_PATHS = {
    "FIRMWARE_DIR": resources.firmware_dir,
    "BUILD_DIR": resources.firmware_build_dir,
    "SIM_BINARY": lambda: resources.firmware_build_dir() / "falcon_sim",
}


def __getattr__(name: str):
    if name in _PATHS:
        return _PATHS[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


BAUDRATES = (115200, 1_000_000)
ENCODERS = ("single", "quadrature")
#: slots per motor turn of the prototype's encoder disks (``enc::kSlotsPerTurn``)
SLOTS_PER_TURN = 320
#: counts per motor turn of each firmware build, as its HELLO reports them: one per rising
#: edge (single), one per edge of channel A (quadrature, x2 decoding; firmware/README.md)
FIRMWARE_COUNTS_PER_TURN = {"single": SLOTS_PER_TURN, "quadrature": 2 * SLOTS_PER_TURN}
#: s of emulated time the board may run on while the PC leaves its bytes unread, for a board
#: that waits for the PC (``EmulatedBoard(host_lead=HOST_LEAD)``): far below the shortest link
#: watchdog the tests set while the PC keeps up (50 ms); a PC that reads each telemetry frame
#: (every 10 ms by default) then feeds the watchdog at most 2 periods + this apart, in
#: firmware time, however long the machine stalls it
HOST_LEAD = 0.01


class EmulatorError(RuntimeError):
    """The emulator could not be built, started or queried."""


def _check_encoder(encoder: str) -> str:
    if encoder not in ENCODERS:
        raise ValueError(f"encoder must be one of {ENCODERS}, got {encoder!r}")
    return encoder


def firmware_elf(baudrate: int, test_hooks: bool = False, encoder: str = "single") -> Path:
    """Path of the firmware ELF built for ``baudrate`` and ``encoder`` (``"single"`` or
    ``"quadrature"``; see ``firmware/Makefile``): ``falcon_fw[_115200][_quad][_test].elf``.
    ``test_hooks``: the test build (1 Mbaud only), which also understands HANG_FOR_TEST."""
    if baudrate not in BAUDRATES:
        raise ValueError(
            f"baudrate must be one of {BAUDRATES} for the built firmware, got {baudrate!r}")
    _check_encoder(encoder)
    name = "falcon_fw" if baudrate == 1_000_000 else f"falcon_fw_{baudrate}"
    if encoder == "quadrature":
        name += "_quad"
    if test_hooks:
        if baudrate != 1_000_000:
            raise ValueError(f"the test build runs at 1000000 baud, got {baudrate!r}")
        name += "_test"
    return resources.firmware_build_dir() / f"{name}.elf"


def encoder_of(params: FalconParams) -> str:
    """The firmware build ``params`` describe: ``"quadrature"`` if ``encoder_quadrature``."""
    return "quadrature" if params.encoder_quadrature else "single"


def board_params(params: FalconParams, encoder: str) -> FalconParams:
    """``params`` with the encoder fields of the firmware build ``encoder``: single 320 counts
    per motor turn, ``encoder_quadrature`` False; quadrature (x2) 640, True. Use these with
    :class:`~falcon_twin.backends.serial.SerialBackend` and
    :class:`~falcon_twin.backends.hil.HilBackend`, which refuse a board whose HELLO differs."""
    return params.replace(encoder_quadrature=_check_encoder(encoder) == "quadrature",
                          encoder_counts_per_turn=FIRMWARE_COUNTS_PER_TURN[encoder])


def encoder_slots(params: FalconParams) -> int:
    """Slots per motor turn of the emulated disk for ``params``: ``encoder_counts_per_turn``
    over the firmware's counts per slot (1 single, 2 quadrature x2)."""
    per_slot = 2 if params.encoder_quadrature else 1
    slots, rest = divmod(params.encoder_counts_per_turn, per_slot)
    if rest or slots < 1:
        raise ValueError(
            f"encoder_counts_per_turn {params.encoder_counts_per_turn} is not a whole number "
            f"of slots for the quadrature firmware (x2: 2 counts per slot)")
    return slots


def ensure_built() -> None:
    """Builds every firmware variant and the emulator host (``make all-bauds sim``, what
    ``scripts/build-firmware.sh`` runs; a no-op when nothing changed) into
    :func:`~falcon_twin.resources.firmware_build_dir`."""
    missing = [tool for tool in ("make", "avr-gcc", "avr-g++", "avr-size", "cc")
               if shutil.which(tool) is None]
    if not Path("/usr/include/simavr/sim_avr.h").is_file():
        missing.append("simavr headers (/usr/include/simavr/sim_avr.h)")
    if missing:
        raise EmulatorError(
            f"cannot build the firmware and emulator: missing {', '.join(missing)}; install "
            f"the Debian packages {TOOLCHAIN_PACKAGES} (scripts/system-deps.sh in a checkout)")
    proc = run_make("all-bauds", "sim")
    if proc.returncode != 0:
        raise EmulatorError(
            f"building the firmware and emulator failed (exit {proc.returncode}):\n"
            f"{proc.stdout}\n{proc.stderr}")


def run_make(*targets: str, **variables) -> subprocess.CompletedProcess:
    """``make -s -C <firmware> [BUILD=<build>] TARGETS VAR=value...`` under the build lock
    that ``scripts/build-firmware.sh`` also takes (several test runs may share the tree); the
    folders are :func:`~falcon_twin.resources.firmware_dir` and
    :func:`~falcon_twin.resources.firmware_build_dir` (``BUILD=`` is passed when that is not
    the Makefile's own ``build/``, and a target ``build/<name>`` is then made there)."""
    source, build_dir = resources.firmware_dir(), resources.firmware_build_dir()
    build_dir.mkdir(parents=True, exist_ok=True)
    args = ["make", "-s", "-C", str(source)]
    if build_dir != source / "build":  # the Makefile's default is build/ beside it
        args.append(f"BUILD={build_dir}")
        targets = tuple(str(build_dir / t[len("build/"):]) if t.startswith("build/") else t
                        for t in targets)
    args += targets
    args += [f"{k}={v}" for k, v in variables.items()]
    with open(build_dir / ".lock", "w") as lock:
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
        "--slots", str(encoder_slots(params)), "--ratio", repr(params.cable_ratio),
    ]


class EmulatedBoard:
    """A running ``falcon_sim``; a context manager. ``speed`` 1.0 is real time, 0 free-running.

    ``theta0`` are the initial joint angles (rad); the homing sensors are active at angles
    at or below ``home_angle`` (rad). ``reset_on_open``: the MCU resets whenever a program
    opens the port, like a real Uno (DTR auto-reset). ``encoder``: the firmware build,
    ``"single"`` or ``"quadrature"``; None (default) takes it from ``params``
    (:func:`encoder_of`); the disk's slots come from ``params`` (:func:`encoder_slots`), so
    forcing the other build makes a mismatch the backends must refuse. ``plant_dt``: seconds
    per plant step, the time resolution of the encoder edges. ``host_lead``: 0 (default) real
    time; else at most 0.1 s, the board waits for a PC that left a byte unread for longer than
    that (emulated s; see the module docstring; only while the line is up and a program has
    the port open; not with ``reset_on_open``). A test of what the board does when the PC
    stops reading (its watchdog) needs 0.
    """

    def __init__(self, params: FalconParams | None = None, *, baudrate: int = 1_000_000,
                 speed: float = 1.0, theta0=(0.3, 0.2, 0.4), home_angle: float = 0.0,
                 build: bool = True, test_hooks: bool = False,
                 reset_on_open: bool = False, encoder: str | None = None,
                 plant_dt: float = 4e-6, host_lead: float = 0.0) -> None:
        self.params = params if params is not None else FalconParams()
        self.baudrate = baudrate
        self.encoder = encoder_of(self.params) if encoder is None else _check_encoder(encoder)
        if not (math.isfinite(plant_dt) and 0 < plant_dt <= 1e-4):
            raise ValueError(f"plant_dt must be within (0, 1e-4] s, got {plant_dt!r}")
        if not (math.isfinite(host_lead) and 0 <= host_lead <= 0.1):
            raise ValueError(f"host_lead must be within 0..0.1 s, got {host_lead!r}")
        if host_lead and reset_on_open:
            raise ValueError("host_lead needs reset_on_open=False (the board reads the PC's "
                             "backlog on the port, which an Uno-like reset must leave closed)")
        self.host_lead = float(host_lead)
        elf = firmware_elf(baudrate, test_hooks, self.encoder)
        self.elf = elf
        if build:
            ensure_built()
        sim_binary = resources.firmware_build_dir() / "falcon_sim"
        if not elf.exists() or not sim_binary.exists():
            raise EmulatorError(f"{elf} or {sim_binary} is missing: build them with "
                                f"ensure_built() (scripts/build-firmware.sh in a checkout)")
        theta0 = [float(t) for t in theta0]
        if len(theta0) != 3 or not all(math.isfinite(t) for t in theta0):
            raise ValueError(f"theta0 must be three finite angles, got {theta0!r}")
        args = [str(sim_binary), str(elf), "--speed", repr(float(speed)),
                "--theta0", ",".join(repr(t) for t in theta0),
                "--home-angle", repr(float(home_angle)),
                "--reset-on-open", "1" if reset_on_open else "0", "--plant-dt", repr(plant_dt),
                "--host-lead", repr(self.host_lead),
                *plant_arguments(self.params)]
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
        """Plant ground truth; times are emulated seconds (see the module docstring). With
        ``host_lead``: ``host_waits`` (times the board waited for the PC), ``host_wait_s``
        (wall seconds it waited, the current wait not counted), ``waiting`` (now)."""
        return self._command("state")

    def link(self, up: bool) -> dict:
        """Cut (``False``) or restore the serial line, both directions, like a cable."""
        return self._command(f"link {1 if up else 0}")

    def load(self, torque) -> dict:
        """Apply an external torque (3,) N m at each joint (positive toward larger angles:
        gravity, a hand back-driving a leg) until changed; ``[0, 0, 0]`` removes it."""
        t = [float(x) for x in torque]
        if len(t) != 3 or not all(math.isfinite(x) for x in t):
            raise ValueError(f"torque must be three finite joint torques in N m, got {torque!r}")
        return self._command("load " + ",".join(repr(x) for x in t))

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


def edge_rate_sweep(encoder: str, duties, *, motors=(0, 1, 2), params: FalconParams | None = None,
                    settle: float = 0.3, measure: float = 0.1, plant_dt: float = 1e-6,
                    speed: float = 1.0, stop_at_first_loss: bool = True,
                    host_lead: float = HOST_LEAD) -> list[dict]:
    """Counting accuracy of the ``encoder`` build against the encoder edge rate, on the
    emulated board: for each duty (the ``motors`` driven, PWM mode, gravity-free plant) spin up
    for ``settle`` s, measure the edge rate and the encoder interrupt over ``measure`` s, stop,
    and compare the board's counts with the plant's true edges once every motor is at rest.
    The motors run at duty x 1, 0.97, 0.94, so their edges drift through every relative phase.

    Returns one dict per duty: ``duty``; ``slots_per_s`` (3,) slot pitches per second per
    encoder (= rising edges of channel A); ``joint_speed`` (3,) rad/s; ``count_error`` (3,)
    board counts minus the true count (signed rising edges for single, signed A edges for
    quadrature); ``isr_cycles`` mean and ``isr_max`` cycles per encoder interrupt (vector
    entry to ``reti``), ``isr_load`` the CPU fraction it took; ``loop_overruns`` control ticks
    more than one period late and ``max_loop_gap_us`` during the level; ``link_lost``: the
    board stopped answering (no telemetry for 2 s) or its link watchdog (0.5 s) tripped, its
    loop starved by the interrupt (the sweep ends there). All times are emulated. Stops after
    the first level that lost a count when ``stop_at_first_loss``. ``host_lead``: the board
    waits for the PC (:class:`EmulatedBoard`; default :data:`HOST_LEAD`), so a PC stalled by a
    loaded machine cannot trip the watchdog: a trip is the board's own starved loop."""
    p = board_params(params if params is not None else FalconParams(), encoder)
    truth_key = "a_edges" if encoder == "quadrature" else "edges"
    scale = np.zeros(3)
    scale[list(motors)] = (1.0, 0.97, 0.94)[:len(motors)]
    rows = []
    with EmulatedBoard(p, speed=speed, plant_dt=plant_dt, host_lead=host_lead) as board, \
            SerialBackend(board.port, p, mode="pwm", control_period=0.01,
                          watchdog=0.5, link_timeout=2.0) as robot:

        def at_rest():
            for _ in range(400):
                st = board.state()
                if all(m["omega"] == 0.0 for m in st["motors"]):
                    return robot.step().counts, np.array([m[truth_key] for m in st["motors"]])
                robot.step()
            raise EmulatorError("the motors did not come to rest within 4 s")

        def run_for(seconds):
            t0 = board.state()["t"]
            while board.state()["t"] - t0 < seconds:
                robot.step()

        robot.write(Command.pwm([0.0, 0.0, 0.0]))
        for duty in duties:
            c0, e0 = at_rest()
            k0 = robot.counters()
            row = {"duty": float(duty), "link_lost": None}
            try:
                robot.write(Command.pwm(duty * scale))
                run_for(settle)
                s0 = board.state()
                run_for(measure)
                s1 = board.state()
                robot.write(Command.pwm([0.0, 0.0, 0.0]))
                c1, e1 = at_rest()
                k1 = robot.counters()
            except LinkLostError as exc:
                s1 = board.state()
                row.update(link_lost=str(exc), joint_speed=np.array(
                    [m["omega"] for m in s1["motors"]]))
                rows.append(row)
                break
            dt = s1["t"] - s0["t"]
            n_isr = s1["isr_n"] - s0["isr_n"]
            cyc = s1["isr_cycles"] - s0["isr_cycles"]
            row.update({
                "slots_per_s": np.array([(b["rising"] - a["rising"]) / dt for a, b in
                                         zip(s0["motors"], s1["motors"], strict=True)]),
                "joint_speed": np.array([m["omega"] for m in s1["motors"]]),
                "count_error": (c1 - c0) - (e1 - e0),
                "isr_cycles": cyc / n_isr if n_isr else 0.0,
                "isr_max": s1["isr_max"],
                "isr_load": cyc / (dt * 16e6),
                "loop_overruns": k1.loop_overruns - k0.loop_overruns,
                "max_loop_gap_us": k1.max_loop_gap_us,
            })
            rows.append(row)
            if stop_at_first_loss and np.any(row["count_error"] != 0):
                break
    return rows
