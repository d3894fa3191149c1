"""The firmware's two encoder builds on the emulated board (the real ELF in simavr): single
channel (rising edges, direction latched from the command) and quadrature (channel B on
D10-D12, x2 decoding). Ground truth comes from the emulator's plant (signed edges of channel
A); every time is emulated (firmware) time. The board waits for a PC stalled by a loaded
machine (tests/emulated.py ``PACED``; the sweeps' own default): no test here is about the
PC's timing.

    .venv/bin/python -m pytest -s tests/test_firmware_encoders.py   # prints the measured limits
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from emulated import PACED, TOLERANT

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


def run_for(robot: SerialBackend, command: Command, seconds: float):
    """``run`` for ``seconds`` of firmware time (after a stall, one step reads several frames)."""
    robot.write(command)
    states = [robot.step()]
    while states[-1].time - states[0].time < seconds:
        states.append(robot.step())
    return states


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
    with EmulatedBoard(p, **PACED) as board, SerialBackend(board.port, p, **TOLERANT) as robot:
        assert robot.hello.encoder == encoder
        assert robot.hello.counts_per_turn == FIRMWARE_COUNTS_PER_TURN[encoder]
        assert robot.board_encoder == encoder
        assert robot.read().extra["encoder"] == encoder


def test_quadrature_counts_equal_the_true_edges_through_reversals():
    with EmulatedBoard(QUAD, **PACED) as board, \
            SerialBackend(board.port, QUAD, **TOLERANT) as robot:
        robot.home()
        c0, e0 = at_rest(robot, board, "quadrature")
        # no direction latch: each reversal is applied at once, mid-motion
        # 0.25 s of firmware time each (at least 1 rad/s: 0.25 rad, 196 counts), every leg
        # moving in every phase
        marks = [e0]
        for v in ([4.0, -3.0, 2.0], [-4.0, 3.0, -5.0], [2.0, 2.0, 6.0], [-1.0, -6.0, -2.0]):
            states = run_for(robot, Command.velocity(v), 0.25)
            assert not any(s.extra["status_bits"] & 0x0700 for s in states)  # nothing held
            marks.append(truth(board, "quadrature"))
        assert np.all(np.abs(np.diff(marks, axis=0)) > 50), marks
        run(robot, Command.velocity([0.0, 0.0, 0.0]), 30)
        c1, e1 = at_rest(robot, board, "quadrature")
        np.testing.assert_array_equal(c1 - c0, e1 - e0)


@pytest.mark.parametrize("encoder", ["single", "quadrature"])
def test_a_leg_back_driven_against_its_command(encoder, capsys):
    """Motor 1 is commanded a small positive duty while an external joint torque (gravity, a
    hand) drives it backward: the quadrature build counts the true motion, the single build
    counts every edge in the latched (commanded) direction, the wrong way."""
    p = board_params(FalconParams(), encoder)
    with EmulatedBoard(p, **PACED) as board, \
            SerialBackend(board.port, p, mode="pwm", **TOLERANT) as robot:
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
    lines = [f"  {encoder}: duty  slots/s (fastest)  joint rad/s  count error  "
             f"ISR cycles mean/max  ISR load  loop overruns  longest loop gap us"]
    for r in rows:
        if r["link_lost"]:
            lines.append(f"  {r['duty']:>12.2f}  link lost at {np.abs(r['joint_speed']).min():.1f}"
                         f" rad/s: {r['link_lost'][:70]}")
            continue
        lines.append(f"  {r['duty']:>12.2f}  {r['slots_per_s'].max():>12.0f}  "
                     f"{np.abs(r['joint_speed']).max():>17.1f}  {str(r['count_error']):>12}  "
                     f"{r['isr_cycles']:>9.0f}/{r['isr_max']:<4}  {r['isr_load']:>8.2f}  "
                     f"{r['loop_overruns']:>6}  {r['max_loop_gap_us']:>8}")
    return "\n".join(lines)


@pytest.mark.parametrize("encoder", ["quadrature", "single"])
def test_three_encoders_count_exactly_until_the_interrupt_starves_the_loop(encoder, capsys):
    """All three encoders at once (duty x 1, 0.97, 0.94, emulated edges 1 us apart), counts
    compared with the plant's at rest after each level, up to the first lost count or the
    link watchdog tripping (the interrupt starving the loop; the board stops its motors).
    By the first level that loses a count the loop misses ticks too."""
    rows = edge_rate_sweep(encoder, [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    with capsys.disabled():
        print("\n" + _sweep_report(encoder, rows))
    exact = [r for r in rows if not r["link_lost"] and np.all(r["count_error"] == 0)]
    assert exact and rows[:len(exact)] == exact  # exact up to the end of the sweep
    # the control loop keeps every tick well above the e-stop's joint speed
    for r in exact:
        if np.abs(r["joint_speed"]).max() < 1.6 * ESTOP_JOINT_SPEED:
            assert r["loop_overruns"] == 0, r
    assert np.abs(exact[-1]["joint_speed"]).min() > 2 * ESTOP_JOINT_SPEED
    if len(exact) < len(rows) and not rows[len(exact)]["link_lost"]:
        # it ended in a lost count: by then the loop slips too (the loop is starved no later
        # than the counts; a link lost instead can also come from the PC's side on a loaded
        # machine, and proves nothing about the order)
        assert any(r["loop_overruns"] > 0 for r in rows[:len(exact) + 1])


def test_edge_rate_at_which_the_first_count_is_lost(capsys):
    """One encoder alone (no other interrupt in the way) up to full duty: x2 decoding loses its
    first count when channel B switches before the interrupt samples it (a quarter slot after
    the A edge); exact below that, far above the e-stop's joint speed."""
    duties = [0.3, 0.4, 0.5, 0.52, 0.54, 0.56, 0.58, 0.6, 0.65, 0.7, 0.8, 1.0]
    rows = edge_rate_sweep("quadrature", duties, motors=(0,))
    with capsys.disabled():
        print("\n" + _sweep_report("quadrature, one encoder", rows))
    assert not any(r["link_lost"] for r in rows)
    lost = [r for r in rows if np.any(r["count_error"] != 0)]
    assert lost, "no count lost up to full duty"
    exact = rows[:-1]
    assert exact and all(np.all(r["count_error"] == 0) for r in exact)
    assert np.all(lost[0]["count_error"][1:] == 0)  # the idle encoders never counted
    limit = exact[-1]["slots_per_s"][0]
    speed = exact[-1]["joint_speed"][0]
    with capsys.disabled():
        print(f"  quadrature x2: exact up to {limit:.0f} slots/s ({2 * limit:.0f} counts/s, "
              f"{speed:.1f} rad/s at the joint); first count lost at "
              f"{lost[0]['slots_per_s'][0]:.0f} slots/s ({lost[0]['joint_speed'][0]:.1f} rad/s)")
    assert speed > 2 * ESTOP_JOINT_SPEED


# ---- the co-simulation: the firmware under simavr driving the MuJoCo plant (gravity) ------
ORIGINAL = FalconParams.preset("original")


def _true_at(cosim, t):
    """Plant joint angles (3,) at emulated time ``t`` from the recorded slices."""
    times = np.array([h[0] + cosim.slice for h in cosim.history])
    theta = np.array([h[2] for h in cosim.history])
    return np.array([np.interp(t, times, theta[:, k]) for k in range(3)])


@pytest.mark.parametrize("encoder", ["single", "quadrature"])
def test_cosimulated_legs_falling_against_their_command(encoder, capsys):
    """Under gravity, with a positive duty too small to hold them, the legs sag against the
    command: the quadrature build's estimate follows the plant within a count, the single
    build counts the fall upward."""
    from falcon_twin.backends.hil import HilBackend

    p = board_params(ORIGINAL, encoder)
    robot = HilBackend(p, mode="pwm", control_period=0.004)
    robot.cosim.record = True
    with robot:
        assert robot.board_encoder == encoder and robot.cosim.elf == firmware_elf(
            1_000_000, encoder=encoder)
        robot.home()
        worst, fell = 0.0, 0.0
        start = None
        for _ in range(75):  # 0.3 s
            robot.write(Command.pwm([0.02, 0.02, 0.02]))
            s = robot.step()
            # the telemetry stamps its time about 1 ms before it samples the counts
            true = _true_at(robot.cosim, s.time + 0.001)
            start = true if start is None else start
            fell = max(fell, float(np.max(start - true)))
            worst = max(worst, float(np.max(np.abs(s.theta1 - true))))
        assert s.extra["encoder"] == encoder
    with capsys.disabled():
        print(f"\n  {encoder}: legs fell {np.degrees(fell):.1f} deg against +0.02 duty, "
              f"estimate off by up to {np.degrees(worst):.2f} deg")
    assert fell > 0.1  # rad
    if encoder == "quadrature":
        assert worst < 2.5 / p.counts_per_radian
    else:
        assert worst > 0.1


def test_hil_backend_refuses_the_other_firmware_build():
    from falcon_twin.backends.hil import HilBackend

    robot = HilBackend(ORIGINAL, encoder="quadrature")  # single-channel params, quad ELF
    assert robot.cosim.elf == firmware_elf(1_000_000, encoder="quadrature")
    with pytest.raises(EncoderMismatchError, match="runs the quadrature encoder firmware"):
        robot.open()
    assert not robot.cosim.running
    # the matching pair opens
    with HilBackend(board_params(ORIGINAL, "quadrature")) as robot:
        assert robot.hello.counts_per_turn == 640
