"""The hardware backend: the Arduino Uno prototype over its serial link (pyserial).

:class:`SerialBackend` speaks the firmware's protocol (:mod:`falcon_twin.protocol`,
``firmware/PROTOCOL.md``). On :meth:`~Backend.open` it waits for the board's hello frame (an
Uno resets when its port opens, about 1.7 s; a board that did not reset is asked for one),
checks the protocol version and configures the link watchdog and the telemetry period. The
board stays idle until the first :meth:`~Backend.write`; from then on every
:meth:`~Backend.step` re-sends the command in force (which also feeds the board's watchdog)
and returns the next telemetry frame, so the loop is paced by the board's clock.

Units on the wire are encoder counts; here they are radians at the joint through
``params.counts_per_radian``. ``theta1 = home_theta1 + counts / counts_per_radian``, counts
being zero where the homing sensor switched on; by default the sensors sit at the model's
home pose, the pose :class:`~falcon_twin.backends.sim.SimBackend` homes to.

A lost link (no telemetry for ``link_timeout``, the port gone, an unexpected hello after a
reset, or the board reporting its watchdog tripped) raises :class:`LinkLostError`, a
``ConnectionError``; after it, ``close()`` and ``open()`` reconnect.
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from collections.abc import Callable

import numpy as np

from falcon_twin import protocol as P
from falcon_twin.backends.base import Backend, BackendError, Command, State
from falcon_twin.model import home_pose  # analytic IGM at the workspace's home
from falcon_twin.params import FalconParams

__all__ = ["SerialBackend", "LinkLostError", "ProtocolVersionError", "BoardRefusedError",
           "EncoderMismatchError"]


class LinkLostError(ConnectionError):
    """The serial link to the board is gone or the board stopped answering."""


class ProtocolVersionError(ConnectionError):
    """The board speaks another protocol version than this package."""


class EncoderMismatchError(ConnectionError):
    """The board's encoder build (HELLO: mode, counts per motor turn) is not the one the
    parameters describe (``FalconParams.encoder_quadrature``, ``encoder_counts_per_turn``)."""


class BoardRefusedError(BackendError):
    """The board refused a command (ACK result other than OK) or reported a fault."""


VELOCITY_WINDOW_US = 20_000  # the board's estimator: counts over 10 control ticks of 2 ms


def _fault_names(faults: int) -> str:
    names = [name for bit, name in P.FAULT_NAMES.items() if faults & bit]
    return ", ".join(names) if names else "none"


class SerialBackend(Backend):
    """The real (or emulated) board behind the :class:`Backend` interface.

    Parameters
    ----------
    port : serial device (``/dev/ttyACM0``, an emulator's pty); unused when ``transport``
        is given.
    params : robot parameters (counts per radian, limits); default ``FalconParams()``.
    baudrate : must match the firmware build (1,000,000 by default, or 115200).
    transport : an open pyserial-like object (``read``, ``write``, ``in_waiting`` and a
        settable ``timeout``); when given it is used instead of opening ``port`` and is not
        closed by :meth:`close`.
    mode : ``"velocity"`` (on-board PID tracks joint-velocity setpoints) or ``"pwm"``; the
        mode of the first command written wins if it differs.
    control_period : seconds between steps; the board's telemetry period (a whole number of
        0.1 ms, 0.2 ms..6 s). State.theta1_dot is estimated here from the telemetry counts
        over 20 ms, as the board does for its own loops.
    watchdog : seconds without a motion command (a setpoint; during homing the homing
        keep-alive) after which the board stops its motors; 0.01..0.5 s.
    link_timeout : seconds without telemetry after which :class:`LinkLostError` is raised.
    hello_timeout : seconds to wait for the board's hello on open; the configuration that
        follows (mode, faults, watchdog and telemetry period, gains, the first telemetry)
        gets as long again, each request re-sent every ``link_timeout`` until answered (they
        are idempotent: a frame lost on the line, or a board or PC slowed by a loaded
        machine, costs a retry, not the connection).
    home_velocity : joint rad/s of the homing move (negative: toward the sensors).
    home_timeout : seconds the board allows for homing.
    home_theta1 : joint angles (rad) at the homing sensors' switching points; None (the
        default) takes the model's home pose (:func:`falcon_twin.model.home_pose`), where
        :class:`SimBackend` homes too, so both report the same angles after homing.
    max_velocity : joint rad/s; setpoints are clipped to it.
    rest_time : seconds without counts (and at zero output) after which a single-channel
        board adopts a reversed command's direction (its direction latch, 0.001..1 s); a host
        that decides the direction itself (a direction observer) sets the minimum, 0.001.
    gains : optional ``(kp, ki, kd, kff)`` for the on-board loops, pwm per count units
        (``firmware/PROTOCOL.md``); None keeps the firmware's defaults.
    clock : monotonic clock in seconds (tests may pass their own).
    """

    def __init__(self, port: str | None = None, params: FalconParams | None = None, *,
                 baudrate: int = 1_000_000, transport=None, mode: str = "velocity",
                 control_period: float = 0.01, watchdog: float = 0.1,
                 link_timeout: float = 0.5, hello_timeout: float = 5.0,
                 home_velocity: float = -0.5, home_timeout: float = 20.0,
                 home_theta1=None, max_velocity: float = 20.0, gains=None,
                 rest_time: float = P.DEFAULT_REST_MS * 1e-3,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(params if params is not None else FalconParams(), control_period)
        if port is None and transport is None:
            raise ValueError("SerialBackend needs a port or a transport, got neither")
        if mode not in ("velocity", "pwm"):
            raise ValueError(f"mode must be 'velocity' or 'pwm', got {mode!r}")
        unit = P.TELEMETRY_UNIT_US * 1e-6
        telemetry_units = round(control_period / unit)
        if (not 2 <= telemetry_units <= P.MAX_TELEMETRY_UNITS
                or abs(telemetry_units * unit - control_period) > 1e-9):
            raise ValueError(
                f"control_period must be a whole number of 0.1 ms in 0.2 ms..6 s (the board's "
                f"telemetry period), got {control_period!r} s")
        watchdog_ms = round(watchdog * 1000)
        if not P.MIN_WATCHDOG_MS <= watchdog_ms <= P.MAX_WATCHDOG_MS:
            raise ValueError(
                f"watchdog must be within {P.MIN_WATCHDOG_MS / 1000:g}.."
                f"{P.MAX_WATCHDOG_MS / 1000:g} s (the board refuses a longer link watchdog: a "
                f"lost PC must stop the motors within half a second), got {watchdog!r} s")
        for name, value in (("link_timeout", link_timeout), ("hello_timeout", hello_timeout),
                            ("home_timeout", home_timeout), ("max_velocity", max_velocity)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if not 0 < home_timeout <= 65.535:
            raise ValueError(f"home_timeout must be within 0..65.535 s, got {home_timeout!r}")
        if home_velocity == 0 or not np.isfinite(home_velocity):
            raise ValueError(f"home_velocity must be finite and non-zero, got {home_velocity!r}")
        if home_theta1 is None:
            home_theta1 = home_pose(self.params).theta1
        home_theta1 = np.asarray(home_theta1, dtype=float)
        if home_theta1.shape != (3,) or not np.all(np.isfinite(home_theta1)):
            raise ValueError(f"home_theta1 must be three finite angles, got {home_theta1!r}")
        if gains is not None and len(gains) != 4:
            raise ValueError(f"gains must be (kp, ki, kd, kff), got {gains!r}")
        self.port = port
        self.baudrate = int(baudrate)
        self.default_mode = mode
        self.watchdog = watchdog_ms / 1000.0
        self.link_timeout = float(link_timeout)
        self.hello_timeout = float(hello_timeout)
        self.home_velocity = float(home_velocity)
        self.home_timeout = float(home_timeout)
        self.home_theta1 = home_theta1
        self.max_velocity = float(max_velocity)
        self._rest_ms = round(rest_time * 1000)
        if not 0 <= self._rest_ms <= 1000:
            raise ValueError(f"rest_time must be within 0..1 s, got {rest_time!r}")
        self.gains = None if gains is None else tuple(float(g) for g in gains)
        self._telemetry_units = telemetry_units
        self._watchdog_ms = watchdog_ms
        self._external = transport
        self._clock = clock
        self._cpr = self.params.counts_per_radian
        self._reset_link_state()

    # -- link plumbing -------------------------------------------------------------------
    def _reset_link_state(self) -> None:
        self._io = None
        self._parser = P.FrameParser()
        self._seq = 0
        self.hello: P.Hello | None = None
        #: the encoder build the board reported in its HELLO ("single" or "quadrature")
        self.board_encoder: str | None = None
        self._hello_seen = 0
        self._acks: dict[int, P.Ack] = {}
        self._sent_type: dict[int, int] = {}  # seq -> type of the last frame sent with it
        self._pongs: dict[int, tuple[P.Pong, float]] = {}
        self._counters: P.Counters | None = None
        self._telemetry: P.Telemetry | None = None
        self._telemetry_count = 0
        self._last_rx = 0.0
        self._time_base = 0  # unwrapped high part of the board clock
        self._last_time_us: int | None = None
        # (unwrapped board us, counts, homed bits) of recent telemetry: the velocity estimate
        self._history: deque[tuple[int, tuple[int, int, int], int]] = deque()
        self._board_mode = P.MODE_IDLE
        self._command: Command | None = None
        self._wire_msg: P._Message | None = None
        self._stream_seqs: deque[int] = deque(maxlen=16)  # recent setpoint frames
        self._keepalive_seqs: list[int] = []  # homing keep-alives sent
        self.rx_gaps = 0  # board frames lost (sequence gaps)
        self._rx_seq: int | None = None

    def _send(self, message: P._Message) -> int:
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFF
        # seq numbers wrap after 256 frames: an ACK still kept for an earlier frame of this
        # number (a late homing keep-alive's, say) must not be taken for this one's
        self._acks.pop(seq, None)
        self._sent_type[seq] = message.TYPE
        try:
            self._io.write(P.encode(message, seq))
        except OSError as exc:  # pyserial's SerialException is an OSError
            raise LinkLostError(f"writing to {self._where()} failed: {exc}") from exc
        return seq

    def send_raw(self, data: bytes) -> None:
        """Write bytes as they are (fault-injection tests, diagnostics)."""
        self._require()
        self._io.write(bytes(data))

    def _where(self) -> str:
        return self.port if self.port is not None else "the transport"

    def _pump(self, wait: bool) -> None:
        """Reads what has arrived and dispatches it; with ``wait``, first waits for one byte
        up to the transport's own timeout (20 ms for the port this backend opens; changing a
        pyserial timeout rewrites the termios, so it is set once)."""
        io = self._io
        try:
            n = io.in_waiting
            if n == 0 and wait:
                data = io.read(1)
                n = io.in_waiting
                if n:
                    data += io.read(n)
            else:
                data = io.read(n) if n else b""
        except OSError as exc:
            raise LinkLostError(f"reading from {self._where()} failed: {exc}") from exc
        now = self._clock()
        # No inter-byte timeout on this side: when this process was busy, the gap it sees is
        # its own; a frame cut short is dropped by the CRC re-scan when the next one comes.
        for frame in self._parser.feed(data):
            self._dispatch(frame, now)

    def _dispatch(self, frame: P.Frame, now: float) -> None:
        try:
            msg = P.decode(frame)
        except P.ProtocolError:
            return  # a checked frame of a type this side does not know: ignore
        if self._rx_seq is not None and frame.seq != (self._rx_seq + 1) & 0xFF:
            self.rx_gaps += 1
        self._rx_seq = frame.seq
        self._last_rx = now
        if isinstance(msg, P.Telemetry):
            if self._last_time_us is not None and msg.time_us < self._last_time_us:
                self._time_base += 1 << 32
            self._last_time_us = msg.time_us
            self._remember(self._time_base + msg.time_us, msg)
            self._telemetry = msg
            self._telemetry_count += 1
        elif isinstance(msg, P.Ack):
            if self._sent_type.get(msg.seq) == msg.acked_type:  # else stale: for a reused seq
                self._acks[msg.seq] = msg
        elif isinstance(msg, P.Pong):
            self._pongs[msg.token] = (msg, now)
        elif isinstance(msg, P.Counters):
            self._counters = msg
        elif isinstance(msg, P.Hello):
            self.hello = msg
            self._hello_seen += 1

    def _wait_for(self, what: str, predicate, timeout: float,
                  keepalive: P._Message | None = None, *, quiet: bool = False):
        """Pumps until ``predicate()`` is truthy; ``keepalive`` is re-sent every third of the
        watchdog (only motion commands feed the board's watchdog: a PING would not). After
        ``timeout`` s: :class:`LinkLostError`, or None if ``quiet``."""
        deadline = self._clock() + timeout
        next_keepalive = self._clock()
        while True:
            result = predicate()
            if result:
                return result
            now = self._clock()
            if now >= deadline:
                # what arrived while this process was not running (a loaded machine can
                # deschedule it past the deadline) is an answer in time, not a lost link
                self._pump(False)
                result = predicate()
                if result or quiet:
                    return result or None
                raise LinkLostError(
                    f"no {what} from {self._where()} within {timeout * 1000:.0f} ms "
                    f"(link lost, wrong baud rate or board not running this firmware)")
            if keepalive is not None and now >= next_keepalive:
                self._keepalive_seqs.append(self._send(keepalive))
                next_keepalive = now + self.watchdog / 3
            self._pump(True)

    def _request(self, message: P._Message, timeout: float | None = None, *,
                 until: float | None = None) -> P.Ack:
        """Sends a command and waits ``timeout`` (default ``link_timeout``) for its ACK;
        refusals raise :class:`BoardRefusedError`. ``until`` (a time on this clock): an
        idempotent request, re-sent every ``timeout`` until answered or ``until`` passes
        (the ACK of any copy answers it)."""
        what = f"ACK of {type(message).__name__}"
        timeout = timeout or self.link_timeout
        start = self._clock()
        seqs = [self._send(message)]

        def answered():
            return next((self._acks.pop(q) for q in seqs if q in self._acks), None)

        while True:
            left = timeout if until is None else min(timeout, until - self._clock())
            ack = self._wait_for(what, answered, max(left, 1e-3), quiet=True)
            if ack is not None:
                break
            if until is None or self._clock() >= until:
                span, tries = timeout, ""
                if len(seqs) > 1:
                    span, tries = self._clock() - start, f", sent {len(seqs)} times"
                raise LinkLostError(
                    f"no {what} from {self._where()} within {span * 1000:.0f} ms{tries} (link "
                    f"lost, wrong baud rate or board not running this firmware)")
            seqs.append(self._send(message))
        if ack.result != P.ACK_OK:
            faults = self._telemetry.faults if self._telemetry else 0
            raise BoardRefusedError(
                f"the board refused {type(message).__name__}: "
                f"{P.ACK_NAMES.get(ack.result, ack.result)} (faults: {_fault_names(faults)})")
        return ack

    # -- Backend hooks -------------------------------------------------------------------
    def _open(self) -> None:
        self._reset_link_state()
        if self._external is not None:
            self._io = self._external
        else:
            import serial  # pyserial; imported here so the package imports without it

            try:
                self._io = serial.Serial(self.port, self.baudrate, timeout=0.02)
            except (serial.SerialException, OSError) as exc:
                raise LinkLostError(f"cannot open serial port {self.port!r}: {exc}") from exc
        try:
            self._handshake()
        except BaseException:
            self._release()
            raise

    def _handshake(self) -> None:
        if hasattr(self._io, "reset_input_buffer"):
            self._io.reset_input_buffer()
        # An Uno resets on open and says hello after its bootloader; otherwise ask for one.
        # (A request that reaches Optiboot makes it start the sketch at once: harmless.)
        deadline = self._clock() + self.hello_timeout
        next_request = self._clock() + 0.25
        while self.hello is None:
            now = self._clock()
            if now >= deadline:
                self._pump(False)  # what came while this process was descheduled counts
                if self.hello is not None:
                    break
                raise LinkLostError(
                    f"no hello from {self._where()} within {self.hello_timeout:.1f} s at "
                    f"{self.baudrate} baud (wrong port or baud rate, or another firmware)")
            if now >= next_request:
                self._send(P.HelloReq())
                next_request = now + 0.25
            self._pump(True)
        if self.hello.protocol_version != P.VERSION:
            raise ProtocolVersionError(
                f"the board speaks protocol version {self.hello.protocol_version} "
                f"(firmware {self.hello.firmware_version}), this package version {P.VERSION}: "
                f"flash the firmware of this checkout (make -C firmware upload PORT=...)")
        if self.hello.n_motors != 3:
            raise ProtocolVersionError(f"the board drives {self.hello.n_motors} motors, expected 3")
        self._check_encoder(self.hello)
        if self.hello.reset_flags & 0x08:
            warnings.warn(
                f"the board on {self._where()} was reset by its hardware watchdog (its loop "
                f"hung); the fault is cleared and the board restarted idle", RuntimeWarning,
                stacklevel=3)
        # the configuration: idempotent requests, each re-sent every link_timeout until
        # answered, within hello_timeout in all
        until = self._clock() + self.hello_timeout
        self._request(P.SetMode(P.MODE_IDLE), until=until)
        self._request(P.ClearFaults(), until=until)
        self._request(P.SetConfig(self._watchdog_ms, self._telemetry_units, self._rest_ms),
                      until=until)
        if self.gains is not None:
            self._request(P.SetGains(0x07, *self.gains), until=until)
        count = self._telemetry_count  # frames come in order: the next one is configured
        self._wait_for("telemetry", lambda: self._telemetry_count > count,
                       max(self.link_timeout, until - self._clock()))
        # A board slow to start (a bootloader, an emulator compiling its plant) answers every
        # HELLO request queued meanwhile: those HELLOs precede the ACKs above, so they are
        # answers, not a reset. A reset from now on is one.
        self._hello_seen = 0

    def _check_encoder(self, hello: P.Hello) -> None:
        want = "quadrature" if self.params.encoder_quadrature else "single"
        cpt = self.params.encoder_counts_per_turn
        if hello.encoder != want or hello.counts_per_turn != cpt:
            raise EncoderMismatchError(
                f"the board on {self._where()} runs the {hello.encoder} encoder firmware "
                f"({hello.counts_per_turn} counts per motor turn), the parameters describe "
                f"{want} encoders with {cpt} counts per motor turn: flash the matching build "
                f"(make -C firmware ENCODER={want} upload PORT=...) or use parameters with "
                f"encoder_quadrature={hello.encoder == 'quadrature'} and "
                f"encoder_counts_per_turn={hello.counts_per_turn} "
                f"(falcon_twin.backends.emulator.board_params)")
        self.board_encoder = hello.encoder

    def _release(self) -> None:
        if self._io is not None and self._external is None:
            try:
                self._io.close()
            except Exception:  # closing a vanished device may fail; nothing left to do
                pass
        self._io = None

    def _close(self) -> None:
        try:
            self._send(P.SetMode(P.MODE_IDLE))  # stop the motors
            self._send(P.SetMode(P.MODE_IDLE))  # twice: one may be lost on a bad line
            self._pump(True)
        except LinkLostError:
            pass  # the board's watchdog stops the motors anyway
        finally:
            self._release()

    def _home(self) -> State:
        speed = self.home_velocity * self._cpr
        self._command = None
        self._wire_msg = None
        self._request(P.Home(0x07, speed, round(self.home_timeout * 1000)))
        self._board_mode = P.MODE_HOMING
        # frames arrive in order: telemetry after the ACK reflects the homing command
        count = self._telemetry_count

        def done():
            t = self._telemetry
            if self._telemetry_count == count:
                return False
            if t.faults & P.FAULT_WATCHDOG:
                raise LinkLostError(
                    f"the board's link watchdog tripped during homing: no command reached it "
                    f"for {self._watchdog_ms} ms")
            if t.faults & P.FAULT_HOME_TIMEOUT:
                raise BoardRefusedError(
                    f"homing timed out after {self.home_timeout:.1f} s: a homing sensor "
                    f"never switched on (status 0x{t.status:04X})")
            return t.mode == P.MODE_IDLE and (t.status & 0x07) == 0x07

        # HOME with mask 0 keeps the homing alive (feeds the board's link watchdog); the board
        # refuses it once homing has ended, so a late one never starts a motion
        self._keepalive_seqs = []
        self._wait_for("end of homing", done, self.home_timeout + 1.0,
                       keepalive=P.Home(0, 0.0, 0))
        for seq in self._keepalive_seqs:  # their ACKs (ok, or bad mode after the end)
            self._acks.pop(seq, None)
        self._board_mode = P.MODE_IDLE
        return self._state()

    def _read(self) -> State:
        self._pump(False)
        if self._telemetry is None:
            self._wait_for("telemetry", lambda: self._telemetry is not None, self.link_timeout)
        return self._state()

    def _write(self, command: Command) -> Command:
        if command.mode == "velocity":
            applied = command.clipped(self.max_velocity)
            counts = tuple(float(v) for v in applied.value * self._cpr)
            msg: P._Message = P.SetVelocity(counts)
            mode = P.MODE_VELOCITY
        else:
            duty = np.round(np.clip(command.value, -1.0, 1.0) * P.PWM_MAX)
            applied = Command.pwm(duty / P.PWM_MAX)
            msg = P.SetPwm(tuple(int(d) for d in duty))
            mode = P.MODE_PWM
        if self._board_mode != mode:
            self._request(P.SetMode(mode))
            self._board_mode = mode
        self._command = applied
        self._wire_msg = msg
        self._stream_seqs.append(self._send(msg))
        return applied

    def _step(self) -> State:
        if self._wire_msg is not None:
            self._stream_seqs.append(self._send(self._wire_msg))  # feeds the board's watchdog
        count = self._telemetry_count
        self._wait_for("telemetry", lambda: self._telemetry_count > count, self.link_timeout)
        state = self._state()  # a reset or a watchdog trip explains a refusal: reported first
        self._check_refusals()
        return state

    def _check_refusals(self) -> None:
        # setpoints are acknowledged only when refused
        for seq in self._stream_seqs:
            ack = self._acks.pop(seq, None)
            if ack is not None and ack.result != P.ACK_OK:
                self._stream_seqs.clear()
                t = self._telemetry
                raise BoardRefusedError(
                    f"the board refused the {type(self._wire_msg).__name__} command: "
                    f"{P.ACK_NAMES.get(ack.result, ack.result)} (board mode "
                    f"{P.MODE_NAMES.get(t.mode, t.mode) if t else '?'}, faults: "
                    f"{_fault_names(t.faults if t else 0)})")

    # -- state ---------------------------------------------------------------------------
    def _remember(self, t_us: int, msg: P.Telemetry) -> None:
        """Keeps the telemetry counts of the last VELOCITY_WINDOW_US (and one sample older)
        for :meth:`_estimate_velocity`; restarts when the homed bits change (the counts jump
        to zero at the homing sensors). O(1) a frame: it runs for every frame received."""
        h = self._history
        homed = msg.status & 0x07
        if h and h[-1][2] != homed:
            h.clear()
        h.append((t_us, msg.counts, homed))
        while len(h) > 2 and t_us - h[1][0] >= VELOCITY_WINDOW_US:
            h.popleft()

    def _estimate_velocity(self) -> np.ndarray:
        """Counts/s over the last VELOCITY_WINDOW_US of telemetry (from the oldest kept
        sample, at least that old once the window has filled): the board's own estimator,
        counts over its last 10 control ticks (20 ms), which the compact telemetry of
        protocol version 2 no longer carries."""
        h = self._history
        if len(h) < 2:
            return np.zeros(3)
        (t0, c0, _), (t1, c1, _) = h[0], h[-1]
        return (np.array(c1, dtype=float) - np.array(c0, dtype=float)) / ((t1 - t0) * 1e-6)

    def _state(self) -> State:
        t = self._telemetry
        if self._hello_seen:
            raise LinkLostError(
                f"the board on {self._where()} reset (hello received mid-run, reset flags "
                f"0x{self.hello.reset_flags:02X}): close() and open() to reconnect")
        if t.faults & P.FAULT_WATCHDOG:
            raise LinkLostError(
                f"the board's link watchdog tripped: no valid command reached it for "
                f"{self._watchdog_ms} ms, so it stopped the motors; close() and open() to "
                f"reconnect")
        counts = np.array(t.counts, dtype=np.int64)
        return State(
            time=(self._time_base + t.time_us) * 1e-6,
            counts=counts,
            theta1=self.home_theta1 + counts / self._cpr,
            theta1_dot=self._estimate_velocity() / self._cpr,
            command=self._command,
            status=t.faults,
            extra={
                "mode": P.MODE_NAMES.get(t.mode, t.mode), "status_bits": t.status,
                "pwm": np.array(t.pwm, dtype=int), "time_us": t.time_us,
                "rx_errors": t.rx_errors, "last_cmd_seq": t.last_cmd_seq,
                "rx_gaps": self.rx_gaps,
                "encoder": self.board_encoder,
            },
        )

    # -- diagnostics ---------------------------------------------------------------------
    def counters(self) -> P.Counters:
        """The board's error and traffic counters (GET_COUNTERS)."""
        self._require()
        self._counters = None
        self._send(P.GetCounters())
        return self._wait_for("COUNTERS", lambda: self._counters, self.link_timeout)

    def ping(self, token: int) -> tuple[float, int]:
        """Round trip of one PING: (seconds on this clock, board time in us)."""
        self._require()
        token &= 0xFFFFFFFF
        self._pongs.pop(token, None)
        t0 = self._clock()
        self._send(P.Ping(token))
        pong, t1 = self._wait_for("PONG", lambda: self._pongs.pop(token, None), self.link_timeout)
        return t1 - t0, pong.time_us

    @property
    def telemetry(self) -> P.Telemetry | None:
        """The last telemetry frame as received."""
        return self._telemetry

