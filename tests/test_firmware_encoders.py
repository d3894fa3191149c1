"""The firmware's two encoder builds on the emulated board (the real ELF in simavr): single
channel (rising edges, direction latched from the command) and quadrature (channel B on
D10-D12, x2 decoding). Ground truth comes from the emulator's plant (signed edges of channel
A); every time is emulated (firmware) time.

    .venv/bin/python -m pytest -s tests/test_firmware_encoders.py   # prints the measured limits
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from falcon_twin import protocol as P
from falcon_twin.backends import Command
from falcon_twin.backends.emulator import (
    BUILD_DIR,
    FIRMWARE_COUNTS_PER_TURN,
    EmulatedBoard,
    board_params,
    edge_rate_sweep,
    encoder_slots,
    ensure_built,
    firmware_elf,
    run_make,
)
from falcon_twin.backends.serial import EncoderMismatchError, SerialBackend
from falcon_twin.params import FalconParams

SINGLE = board_params(FalconParams(), "single")
QUAD = board_params(FalconParams(), "quadrature")
#: the controllers' e-stop threshold (SafetyLayer.estop_velocity), rad/s at the joint: the
#: encoders must count exactly at least up to it, or the e-stop cannot see a runaway leg
ESTOP_JOINT_SPEED = 25.0


def truth(board: EmulatedBoard, encoder: str) -> np.ndarray:
    """The plant's true count: signed A edges (x2) or signed rising edges (single)."""
    key = "a_edges" if encoder == "quadrature" else "edges"
    return np.array([m[key] for m in board.state()["motors"]])


def at_rest(robot: SerialBackend, board: EmulatedBoard, encoder: str):
    """Board counts and the true count, taken once every motor is at rest."""
    for _ in range(300):
        if all(m["omega"] == 0.0 for m in board.state()["motors"]):
            break
        robot.step()
    else:
        pytest.fail(f"motors did not come to rest: {board.state()['motors']}")
    return robot.step().counts, truth(board, encoder)


def run(robot: SerialBackend, command: Command, steps: int):
    robot.write(command)
    return [robot.step() for _ in range(steps)]


def test_build_variants_have_their_own_elfs_and_fit_the_uno():
    ensure_built()
    names = {firmware_elf(b, t, e).name for b in (1_000_000, 115200) for e in ("single",
             "quadrature") for t in ((False, True) if b == 1_000_000 else (False,))}
    assert names == {"falcon_fw.elf", "falcon_fw_test.elf", "falcon_fw_115200.elf",
                     "falcon_fw_quad.elf", "falcon_fw_quad_test.elf",
                     "falcon_fw_115200_quad.elf"}
    for name in names:
        assert (BUILD_DIR / name).exists(), name
    proc = run_make("size", ENCODER="quadrature")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "falcon_fw_quad.elf: flash" in proc.stdout
    proc = run_make("size", ENCODER="x4")
    assert proc.returncode != 0 and "ENCODER must be single or quadrature" in proc.stderr
    with pytest.raises(ValueError, match="encoder"):
        firmware_elf(1_000_000, encoder="x4")


def test_native_core_tests_pass_on_the_quadrature_build():
    proc = run_make("build/test_core_quad")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = subprocess.run([str(BUILD_DIR / "test_core_quad"), "--no-colors",
                          "--test-case=*quadrature*,*hello*,*pwm mode*"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Status: SUCCESS" in out.stdout, out.stdout


@pytest.mark.parametrize("encoder", ["single", "quadrature"])
def test_hello_reports_the_encoder_build(encoder):
    p = board_params(FalconParams(), encoder)
    assert encoder_slots(p) == 320  # the prototype's disks, whichever build
    with EmulatedBoard(p) as board, SerialBackend(board.port, p) as robot:
        assert robot.hello.encoder == encoder
        assert robot.hello.counts_per_turn == FIRMWARE_COUNTS_PER_TURN[encoder]
        assert robot.board_encoder == encoder
        assert robot.read().extra["encoder"] == encoder


def test_quadrature_counts_equal_the_true_edges_through_reversals():
    with EmulatedBoard(QUAD) as board, SerialBackend(board.port, QUAD) as robot:
        robot.home()
        c0, e0 = at_rest(robot, board, "quadrature")
        # no direction latch: each reversal is applied at once, mid-motion
        for v in ([4.0, -3.0, 2.0], [-4.0, 3.0, -5.0], [2.0, 2.0, 6.0], [-1.0, -6.0, -2.0]):
            states = run(robot, Command.velocity(v), 25)
            assert not any(s.extra["status_bits"] & 0x0700 for s in states)  # nothing held
        run(robot, Command.velocity([0.0, 0.0, 0.0]), 30)
        c1, e1 = at_rest(robot, board, "quadrature")
        assert np.all(np.abs(e1 - e0) > 100)
        np.testing.assert_array_equal(c1 - c0, e1 - e0)


@pytest.mark.parametrize("encoder", ["single", "quadrature"])
def test_a_leg_back_driven_against_its_command(encoder, capsys):
    """Motor 1 is commanded a small positive duty while an external joint torque (gravity, a
    hand) drives it backward: the quadrature build counts the true motion, the single build
    counts every edge in the latched (commanded) direction, the wrong way."""
    p = board_params(FalconParams(), encoder)
    with EmulatedBoard(p) as board, SerialBackend(board.port, p, mode="pwm") as robot:
        run(robot, Command.pwm([0.0, 0.0, 0.0]), 5)  # at rest; the latch starts at +1
        c0, e0 = at_rest(robot, board, encoder)
        rising0 = board.state()["motors"][0]["rising"]
        board.load([-0.1, 0.0, 0.0])  # N m at the joint: more than the 0.05 duty holds
        states = run(robot, Command.pwm([0.05, 0.0, 0.0]), 30)
        assert board.state()["motors"][0]["omega"] < -2.0  # rad/s: backward, against +0.05
        assert all(s.extra["pwm"][0] > 0 for s in states[2:])  # the command stayed positive
        board.load([0.0, 0.0, 0.0])
        run(robot, Command.pwm([0.0, 0.0, 0.0]), 20)
        c1, e1 = at_rest(robot, board, encoder)
        rising = board.state()["motors"][0]["rising"] - rising0
        moved, counted = (e1 - e0)[0], (c1 - c0)[0]
        with capsys.disabled():
            print(f"\n  {encoder}: leg back-driven {moved:+d} true counts, board counted "
                  f"{counted:+d}")
        assert moved < -100
        if encoder == "quadrature":
            assert counted == moved
        else:
            # one channel: every rising edge counted +1, the motion was backward
            assert counted == rising and counted == -moved


@pytest.mark.parametrize("params,encoder", [(SINGLE, "quadrature"), (QUAD, "single"),
                                            (FalconParams.preset("novint"), "quadrature")])
def test_serial_backend_refuses_a_board_with_another_encoder_build(params, encoder):
    # the board runs `encoder`, the parameters describe something else
    with EmulatedBoard(params, encoder=encoder) as board:
        robot = SerialBackend(board.port, params)
        with pytest.raises(EncoderMismatchError) as err:
            robot.open()
        assert not robot.connected
        msg = str(err.value)
        board_cpt = FIRMWARE_COUNTS_PER_TURN[encoder]
        want = "quadrature" if params.encoder_quadrature else "single"
        assert f"runs the {encoder} encoder firmware ({board_cpt} counts per motor turn)" in msg
        assert f"describe {want} encoders with {params.encoder_counts_per_turn} counts" in msg
        assert f"ENCODER={want}" in msg and f"encoder_counts_per_turn={board_cpt}" in msg


def test_hello_mismatch_is_a_connection_error_naming_both():
    assert issubclass(EncoderMismatchError, ConnectionError)
    hello = P.Hello(P.VERSION, 0, 1, 0, 3, 1, 2000, 100, 10, 30, P.ENCODER_QUADRATURE, 640)
    assert P.decode(P.FrameParser().feed(P.encode(hello, 3))[0]) == hello
    assert hello.encoder == "quadrature"
    assert P.Hello(*hello._fields()[:10], 7, 640).encoder == "unknown (7)"


def _sweep_report(encoder, rows) -> str:
    lines = [f"  {encoder}: duty  slots/s per encoder (min)  joint rad/s  count error  "
             f"ISR cycles mean/max  ISR load  loop overruns"]
    for r in rows:
        lines.append(f"  {r['duty']:>12.2f}  {r['slots_per_s'].min():>12.0f}  "
                     f"{np.abs(r['joint_speed']).min():>17.1f}  {str(r['count_error']):>12}  "
                     f"{r['isr_cycles']:>9.0f}/{r['isr_max']:<4}  {r['isr_load']:>8.2f}  "
                     f"{r['loop_overruns']:>6}")
    return "\n".join(lines)


@pytest.mark.slow
@pytest.mark.parametrize("encoder", ["quadrature", "single"])
def test_edge_rate_at_which_the_first_count_is_lost(encoder, capsys):
    """All three encoders at the same rising speed (emulated edges 1 us apart); after each
    level the board's counts are compared with the plant's at rest. Exact up to the first
    lost count, and that limit lies above the e-stop's joint speed."""
    duties = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    rows = edge_rate_sweep(encoder, duties)
    with capsys.disabled():
        print("\n" + _sweep_report(encoder, rows))
    lost = [r for r in rows if np.any(r["count_error"] != 0)]
    exact = rows[:-1] if lost else rows
    assert exact, "counts were lost at the lowest edge rate"
    for r in exact:
        assert np.all(r["count_error"] == 0)
    # the highest rate counted exactly: slots/s of the slowest encoder at that level
    limit_slots = exact[-1]["slots_per_s"].min()
    limit_joint = np.abs(exact[-1]["joint_speed"]).min()
    first_loss = (f"first loss at {lost[0]['slots_per_s'].min():.0f} slots/s "
                  f"({np.abs(lost[0]['joint_speed']).min():.1f} rad/s at the joint)"
                  if lost else "no loss up to full duty")
    with capsys.disabled():
        print(f"  {encoder}: exact up to {limit_slots:.0f} slots/s per encoder "
              f"({limit_joint:.1f} rad/s at the joint); {first_loss}")
    assert limit_joint > ESTOP_JOINT_SPEED
