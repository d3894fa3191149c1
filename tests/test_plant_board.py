"""The board's velocity loop in Python (falcon_twin.plant.board) against the firmware's own core.

``firmware/tests/board_loop.cpp`` compiles ``firmware/core/`` natively on the fake HAL and
runs a script of protocol frames and encoder counts; :class:`BoardVelocityLoop` runs the same
script. Every poll is compared exactly: the pwm given to the motor, the counting direction,
the held reversals, the mode, and the float32 velocity estimate and PID integral bit for bit.
The scripts: setpoint steps and reversals on a responding plant, saturation and windup on a
stalled motor, random gains/setpoints/tick jitter/pwm-mode segments/refused frames, on both
encoder builds. A perturbed gain must make the comparison fail.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from falcon_twin.backends.emulator import BUILD_DIR, run_make
from falcon_twin.plant.board import DEFAULT_GAINS, BoardVelocityLoop, pwm_duty
from falcon_twin.protocol import MODE_PWM, MODE_VELOCITY

_BUILT: dict[str, str] = {}


def _driver(encoder: str) -> str:
    name = "board_loop" if encoder == "single" else "board_loop_quad"
    if name not in _BUILT:
        proc = run_make(f"build/{name}")
        assert proc.returncode == 0, f"building {name} failed:\n{proc.stdout}\n{proc.stderr}"
        _BUILT[name] = str(BUILD_DIR / name)
    return _BUILT[name]


def _firmware(script: list[str], encoder: str) -> list[str]:
    out = subprocess.run([_driver(encoder)], input="\n".join(script) + "\n",
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == len(script), (len(lines), len(script), out.stderr[-2000:])
    return lines


def _hexf(x) -> str:
    return float(np.float32(x)).hex()


class _Python:
    """Runs one script line on a BoardVelocityLoop and answers as the driver does."""

    def __init__(self, encoder: str, gains=DEFAULT_GAINS) -> None:
        self.loop = BoardVelocityLoop(3, encoder=encoder, gains=gains)
        self.counts = np.zeros(3, np.int64)

    def run(self, line: str) -> tuple:
        op, *f = line.split()
        t = int(f[0])
        loop = self.loop
        try:
            if op == "B":
                self.counts = np.array([int(x) for x in f[1:4]], np.int64)
                loop.begin(t, self.counts)
            elif op == "C":
                loop.set_rest_ms(int(f[3]))
            elif op == "M":
                loop.set_mode(int(f[1]), t)
            elif op == "V":
                loop.set_velocity([float.fromhex(x) for x in f[1:4]])
            elif op == "P":
                loop.set_pwm([int(x) for x in f[1:4]], self.counts, t)
            elif op == "G":
                loop.set_gains([float.fromhex(x) for x in f[2:6]], int(f[1]))
            elif op == "T":
                self.counts = np.array([int(x) for x in f[1:4]], np.int64)
                loop.poll(t, self.counts)
                hold = int(np.dot(loop.holding, [1, 2, 4]))
                return ("T", t, loop.mode, *loop.output.tolist(), *loop.count_dir.tolist(), hold,
                        *(float(v) for v in loop.velocity), *(float(v) for v in loop.integral))
        except ValueError:
            return ("A", "refused")
        return ("A", 0)


def _parse(line: str) -> tuple:
    op, *f = line.split()
    if op == "A":
        return ("A", 0 if f[0] == "0" else "refused")
    ints = [int(x) for x in f[:9]]
    return ("T", *ints, *(float.fromhex(x) for x in f[9:15]))


_FIELDS = ("op", "t", "mode", "out0", "out1", "out2", "dir0", "dir1", "dir2", "hold",
           "v0", "v1", "v2", "integral0", "integral1", "integral2")


def _compare(script: list[str], encoder: str, gains=DEFAULT_GAINS) -> tuple[int, str | None]:
    """(ticks compared, the first difference or None)."""
    fw = _firmware(script, encoder)
    py = _Python(encoder, gains)
    ticks = 0
    for k, (line, ref) in enumerate(zip(script, fw, strict=True)):
        want, got = _parse(ref), py.run(line)
        if want != got:
            diff = [f"{name}: firmware {a!r}, python {b!r}"
                    for name, a, b in zip(_FIELDS, want, got, strict=False) if a != b]
            return ticks, f"line {k} ({line!r}): " + "; ".join(diff or [f"{want} vs {got}"])
        ticks += want[0] == "T"
    return ticks, None


# ---- scripts ---------------------------------------------------------------------------
class _Script:
    """Builds a script; a toy first-order motor (counts/s follow 160 x pwm with a 45 ms lag)
    makes the counts respond to the Python loop's output, so the loop runs closed (the counts
    are then fixed inputs for both sides). ``stall`` holds a motor still (windup)."""

    def __init__(self, rng: np.random.Generator, encoder: str, rest_ms: int = 30) -> None:
        self.lines: list[str] = []
        self.shadow = _Python(encoder)  # only to close the toy loop
        self.rng = rng
        self.t = 1000
        self.pos = np.zeros(3)
        self.w = np.zeros(3)
        self.counts = np.zeros(3, np.int64)
        self.stall = np.zeros(3, bool)
        self.cmd("B", 0, 0, 0)
        self.cmd("C", 500, 0, rest_ms)  # watchdog 500 ms, telemetry off

    def cmd(self, op: str, *args) -> None:
        text = " ".join(a if isinstance(a, str) else str(a) for a in args)
        line = f"{op} {self.t} {text}"
        self.lines.append(line)
        self.shadow.run(line)

    def velocity(self, v) -> None:
        self.cmd("V", *(_hexf(x) for x in v))

    def gains(self, mask: int, g) -> None:
        self.cmd("G", mask, *(_hexf(x) for x in g))

    def run(self, us: int, step=1000, jitter: int = 0) -> None:
        end = self.t + us
        while self.t < end:
            dt = step + (int(self.rng.integers(-jitter, jitter + 1)) if jitter else 0)
            self.t += max(dt, 1)
            out = self.shadow.loop.output.astype(float)
            tau = 0.045
            h = dt * 1e-6
            self.w += (160.0 * out - self.w) * h / (tau + h)
            self.w[self.stall] = 0.0
            new = self.pos + self.w * h
            edges = np.abs(np.floor(new) - np.floor(self.pos)).astype(np.int64)
            self.pos = new
            self.counts = self.counts + self.shadow.loop.count_dir * edges
            self.cmd("T", *self.counts.tolist())


def _steps_and_reversals(rng, encoder) -> list[str]:
    s = _Script(rng, encoder)
    s.cmd("M", MODE_VELOCITY)
    for v in ([2000, -1500, 500], [-2500, 1500, 0], [0, 0, -3000], [8000, -8000, 2000], [0, 0, 0]):
        for _ in range(4):  # re-sent every 100 ms, as a PC does (feeds the link watchdog)
            s.velocity(v)
            s.run(100_000)
    return s.lines


def _saturation_and_windup(rng, encoder) -> list[str]:
    s = _Script(rng, encoder)
    s.stall[:] = [True, True, False]
    s.cmd("M", MODE_VELOCITY)
    s.gains(0b111, (0.02, 2.0, 0.0, 0.005))
    for v in ([50_000, -50_000, 50_000], [300, -300, -50_000], [-20_000, 20_000, 1000]):
        for _ in range(3):
            s.velocity(v)
            s.run(100_000)
        s.stall[:] = ~s.stall  # released: the held-up integral unwinds
    return s.lines


def _random(rng, encoder, rest_ms=None) -> list[str]:
    s = _Script(rng, encoder, rest_ms=int(rng.integers(0, 60)) if rest_ms is None else rest_ms)
    s.cmd("M", MODE_VELOCITY)
    for _ in range(30):
        r = rng.random()
        if r < 0.1:
            g = (rng.uniform(0, 0.05), rng.uniform(0, 3), rng.choice([0.0, rng.uniform(0, 2e-4)]),
                 rng.uniform(0, 0.01))
            s.gains(int(rng.integers(1, 8)), g)
        elif r < 0.2:
            s.cmd("M", int(rng.choice([0, 1, 2])))
        elif r < 0.3:
            s.cmd("P", *rng.integers(-255, 256, 3).tolist())  # refused unless in pwm mode
        elif r < 0.35:
            s.velocity(rng.uniform(-2e5, 2e5, 3))  # mostly out of range: refused
        else:
            s.velocity(rng.uniform(-6000, 6000, 3) * (rng.random(3) < 0.8))
        s.stall[:] = rng.random(3) < 0.15
        s.run(int(rng.integers(20_000, 120_000)), step=int(rng.integers(200, 1500)),
              jitter=int(rng.integers(0, 400)))
        if rng.random() < 0.1:  # a late tick
            s.run(int(rng.integers(4_000, 9_000)), step=int(rng.integers(4_000, 9_000)))
    return s.lines


CASES = {
    "steps_and_reversals": _steps_and_reversals,
    "saturation_and_windup": _saturation_and_windup,
    "random_rest_0": lambda rng, encoder: _random(rng, encoder, rest_ms=0),
    "random": _random,
}


@pytest.mark.parametrize("encoder", ["single", "quadrature"])
@pytest.mark.parametrize("case", list(CASES))
def test_python_board_loop_equals_the_firmware_core(case, encoder):
    script = CASES[case](np.random.default_rng(13), encoder)
    ticks, diff = _compare(script, encoder)
    assert diff is None, f"{case}, {encoder} build: Python and firmware differ at {diff}"
    assert ticks > 500


def test_scripts_exercise_what_they_claim():
    """The scripts reach the cases they name (else the parity above would prove little)."""
    seen = {"sat": False, "hold": False, "reverse": False, "pwm": False}
    for case in CASES:
        py = _Python("single")
        last_dir = None
        for line in CASES[case](np.random.default_rng(13), "single"):
            r = py.run(line)
            if r[0] != "T":
                continue
            out, dirs, hold = np.array(r[3:6]), np.array(r[6:9]), r[9]
            seen["sat"] |= bool(np.any(np.abs(out) == 255) and py.loop.mode == MODE_VELOCITY)
            seen["hold"] |= hold != 0
            seen["reverse"] |= last_dir is not None and bool(np.any(dirs != last_dir))
            seen["pwm"] |= py.loop.mode == MODE_PWM and bool(np.any(out != 0))
            last_dir = dirs
    assert all(seen.values()), seen


@pytest.mark.parametrize("perturb", ["kp", "ki", "kff", "window"])
def test_parity_fails_on_a_perturbed_loop(perturb, monkeypatch):
    """The comparison can fail: a gain 1 % off, or a velocity window of 9 ticks instead of 10,
    is found within the first scripts' ticks."""
    gains = DEFAULT_GAINS
    if perturb == "window":
        import falcon_twin.plant.board as board
        monkeypatch.setattr(board, "WINDOW", 9)
    else:
        gains = gains._replace(**{perturb: getattr(gains, perturb) * 1.01})
    _, diff = _compare(_steps_and_reversals(np.random.default_rng(13), "single"), "single", gains)
    assert diff is not None, f"a perturbed {perturb} went unnoticed"


def test_pwm_duty_is_analogwrite():
    assert pwm_duty([0, 1, 127, 254, 255, -255, -1]).tolist() == [
        0.0, 2 / 256, 128 / 256, 255 / 256, 1.0, -1.0, -2 / 256]


def test_bad_inputs_name_the_problem():
    loop = BoardVelocityLoop()
    with pytest.raises(ValueError, match="velocity mode"):
        loop.set_velocity([1, 2, 3])
    loop.set_mode(MODE_VELOCITY, 0)
    with pytest.raises(ValueError, match="counts/s"):
        loop.set_velocity([1e6, 0, 0])
    with pytest.raises(ValueError, match="counts must be 3 integers"):
        loop.poll(5000, [0.5, 0, 0])
    with pytest.raises(ValueError, match="gain kp"):
        loop.set_gains((-1, 0, 0, 0))
    with pytest.raises(ValueError, match="encoder"):
        BoardVelocityLoop(encoder="x4")
