"""The command line's one grammar, over every sub-command (found by walking the parser, so a new
command is covered without editing this file): ``--help`` exits 0; bad arguments (an unknown
robot, NaN, a negative count, a missing argument, an unknown option) exit 2 with one line on
stderr and no traceback. In-process (``main(argv)``) except where a real process matters."""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from falcon_twin.cli import build_parser, common, main
from falcon_twin.logs import RunLogWriter
from falcon_twin.params import PRESETS, FalconParams

ROOT = Path(__file__).resolve().parents[1]


def _leaves(parser: argparse.ArgumentParser, path=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


LEAVES = dict(_leaves(build_parser()))
COMMANDS = sorted(LEAVES)

#: a bad value for each argument type of the grammar, and what the message must say
BAD = {common.robot: ("nosuch", "neither a preset"),
       common.finite_float: ("nan", "must be finite"),
       common.positive_float: ("nan", "must be finite"),
       common.nonnegative_float: ("-1", "must not be negative"),
       common.positive_int: ("-1", "must be a positive whole number"),
       common.nonnegative_int: ("-1", "must not be negative")}


def _run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(code, err, *expected):
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for text in expected:
        assert text in lines[0], lines[0]


def test_every_subcommand_is_walked():
    assert len(COMMANDS) >= 26  # ik ... guidance-plan at the time of writing
    for name in ("ik", "guidance", "sysid", "excite", "tune", "optimize", "design", "demo"):
        assert any(c[0] == name for c in COMMANDS)


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_help_exits_0(command, capsys):
    code, out, err = _run([*command, "--help"], capsys)
    assert code == 0 and "usage: falcon-twin " + " ".join(command) in out, err


def _bad_calls(command):
    """(argv, expected text) for each typed option or positional of ``command``."""
    parser = LEAVES[command]
    positionals = [a for a in parser._actions if not a.option_strings and a.nargs != "?"]
    valid = ["original" if a.type is common.robot else "0" for a in positionals]
    calls = []
    if any(a.required for a in parser._actions if a.option_strings) or any(
            g.required for g in parser._mutually_exclusive_groups):
        calls.append((list(command), "required"))  # a required option: reported first
    else:
        calls.append(([*command, *valid, "--no-such-option"],
                      "unrecognized arguments: --no-such-option"))
        if positionals:
            calls.append((list(command), "required"))
    for action in parser._actions:
        if action.type not in BAD:
            continue
        value, text = BAD[action.type]
        values = [value] * (action.nargs if isinstance(action.nargs, int) else 1)
        if action.option_strings:
            calls.append(([*command, action.option_strings[0], *values], text))
        else:  # a positional: the bad value in its place, the others placeholders
            args = [value if a is action else v for a, v in zip(positionals, valid, strict=True)]
            calls.append(([*command, *args], text))
    return calls


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_bad_arguments_exit_2_with_one_line(command, capsys):
    calls = _bad_calls(command)
    for argv, text in calls:
        code, _, err = _run(argv, capsys)
        _one_line_error(code, err, text, "falcon-twin " + " ".join(command))


def test_the_grammar_is_one():
    """One spelling per concept across the commands: no --preset/--params, --address,
    --no-progress/--progress, --jobs, --encoders; times in s unless the name ends in -ms."""
    old = {"--preset", "--params", "--plant-params", "--address", "--no-progress", "--progress",
           "--jobs", "--encoders", "--control-period", "--link-delay", "--max-delay"}
    for command, parser in LEAVES.items():
        flags = {f for a in parser._actions for f in a.option_strings}
        assert not flags & old, (command, flags & old)
        for a in parser._actions:  # robots through the one resolver (model write: presets)
            if "--robot" in a.option_strings or a.metavar == "PRESET_OR_FILE":
                assert a.type is common.robot or set(a.choices) <= set(PRESETS), command
        if "--encoder" in flags:
            enc = next(a for a in parser._actions if "--encoder" in a.option_strings)
            assert set(enc.choices) <= set(common.ENCODERS), command
    helps = " ".join(" ".join(p.format_help().split()) for p in LEAVES.values())
    assert "--quiet" in helps and "--scheduler" in helps


def test_robot_preset_or_file_everywhere(tmp_path, capsys):
    pick = ROOT / "models" / "designs" / "pick.toml"
    code, out, err = _run(["ik", "0", "0", "150", "--robot", str(pick)], capsys)
    assert code == 0 and "robot design-pick" in out, err
    # JSON, the same tables
    (tmp_path / "r.json").write_text('{"name": "j", "geometry": {"a": 70}}')
    code, out, err = _run(["params", "show", str(tmp_path / "r.json")], capsys)
    assert code == 0 and "a = 70.0" in out, err
    # an error in the file's units: the file says mm, so does the message
    (tmp_path / "bad.toml").write_text("[geometry]\na = -5\n")
    code, _, err = _run(["fk", "10", "10", "10", "--robot", str(tmp_path / "bad.toml")], capsys)
    _one_line_error(code, err, "bad.toml: a must be positive, got -5.0 mm")
    (tmp_path / "bad2.toml").write_text("[limits]\ntheta1_range = [100, -45]\n")
    code, _, err = _run(["guidance-plan", "--robot", str(tmp_path / "bad2.toml")], capsys)
    _one_line_error(code, err, "theta1_range must be (low, high) with low < high, got "
                               "[100.0, -45.0] deg")


def test_values_refused_before_anything_runs(tmp_path, capsys):
    """The cases issue 14 lists: hil --speed nan, sysid --max-iters -1, a log that is not an
    excitation run."""
    code, _, err = _run(["hil", "--speed", "nan", "--duration", "1"], capsys)
    _one_line_error(code, err, "--speed", "must be finite")
    log = tmp_path / "g.csv"
    with RunLogWriter(log, FalconParams(), backend="sim", experiment="guidance") as w:
        for k in range(20):
            w.append(time=0.01 * k, mode="pwm", command=[0.1, 0, 0], counts=[k, 0, 0],
                     theta1=[0, 0, 0], theta1_dot=[0, 0, 0])
    code, _, err = _run(["sysid", str(log), "--max-iters", "-1"], capsys)
    _one_line_error(code, err, "--max-iters", "must be a positive whole number")
    code, _, err = _run(["sysid", str(log), "--out", str(tmp_path / "o"), "--quiet"], capsys)
    _one_line_error(code, err, "g.csv is not an excitation run", "'guidance'")


def test_a_log_cut_short_is_reported_on_one_line(tmp_path, capsys):
    path = tmp_path / "a.csv"
    with RunLogWriter(path, FalconParams(), backend="sim") as w:
        for k in range(30):
            w.append(time=0.01 * k, mode="pwm", command=[0.1, 0, 0], counts=[k, 0, 0],
                     theta1=np.full(3, 0.01 * k), theta1_dot=[0, 0, 0])
    text = path.read_text()
    path.write_text(text[: text.rstrip("\n").rfind(",")])
    code, out, err = _run(["replay", str(path), "--html", str(tmp_path / "a.html")], capsys)
    assert code == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("falcon-twin replay: warning: "), err
    assert "a.csv: the last row (line 33" in lines[0] and "dropped, 29 rows read" in lines[0]


def test_a_real_process_exits_2_without_a_traceback():
    proc = subprocess.run([sys.executable, "-m", "falcon_twin", "ellipse", "--robot", "nosuch"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        "falcon-twin ellipse: error: argument --robot: 'nosuch' is neither a preset (novint, "
        "optimized, original) nor a file (see falcon-twin ellipse --help)"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "Ctrl-C"])
def test_replay_frees_its_port_and_children_on_sigterm_as_on_ctrl_c(sig, tmp_path):
    path = tmp_path / "a.csv"
    with RunLogWriter(path, FalconParams(), backend="sim") as w:
        for k in range(20):
            w.append(time=0.01 * k, mode="pwm", command=[0, 0, 0], counts=[0, 0, 0],
                     theta1=np.full(3, 0.01 * k), theta1_dot=[0, 0, 0])
    port = _free_port()
    cli = subprocess.Popen([sys.executable, "-m", "falcon_twin", "replay", str(path), "--http-port",
                            str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        line = cli.stdout.readline()  # blocks until the server is up (or the CLI died)
        assert line.startswith(f"replay at http://127.0.0.1:{port}/"), (line, cli.stderr.read())
        with pytest.raises(OSError):  # the server holds the port
            socket.create_server(("127.0.0.1", port)).close()
        servers = [int(p) for p in os.listdir("/proc") if p.isdigit() and _ppid(int(p)) == cli.pid]
        assert len(servers) == 1
        cli.send_signal(sig)
        assert cli.wait(timeout=20) == 0, cli.stderr.read()
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert not _group_alive(servers[0])  # the server's whole process group is gone
    socket.create_server(("127.0.0.1", port)).close()  # and the port is free again


def _ppid(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[1])


def test_sysid_chatter_goes_to_the_stream_given_not_stdout(tmp_path, capsys):
    """The optimiser's per-iteration lines (mujoco.minimize) go where sysid.identify is told
    (falcon-twin sysid: DIR/optimizer.log), never to stdout."""
    import io

    from falcon_twin.backends.sim import SimBackend
    from falcon_twin.logs import RunLog
    from falcon_twin.twin import sysid
    from falcon_twin.twin.excite import run_excitation

    path = tmp_path / "exc.csv"
    with SimBackend(FalconParams.preset("original"), control_period=0.005) as robot:
        run_excitation(robot, path, episodes=2, seed=1, backend="sim", lift=0.2, drop=0.3)
    capsys.readouterr()
    stream = io.StringIO()
    result = sysid.identify(RunLog.load(path), max_iters=1, output=stream)
    out = capsys.readouterr().out
    assert "iter:" not in out and out == ""
    # stage 1 (at most 3 iterations) and stage 2 (1): a line each, "iter: k ..."
    assert 2 <= stream.getvalue().count("iter:") <= 4 and result.iterations >= 1


def test_excite_shows_a_progress_bar_unless_quiet(tmp_path, capsys):
    """falcon-twin excite on the co-simulation: a tqdm bar over its control periods on
    stderr, the run log in --out; --quiet: nothing on stderr."""
    from falcon_twin.logs import RunLog

    code, out, err = _run(["excite", "--episodes", "1", "--out", str(tmp_path / "a")], capsys)
    assert code == 0, err
    # 0.6 s of rest + 1.45 s at 5 ms, and the period after the last command
    assert "excite: 100%" in err and "411/411" in err
    log = RunLog.load(tmp_path / "a" / "excitation.csv")
    assert log.meta["experiment"] == "sysid-excitation" and len(log.meta["episodes"]) == 1
    assert len(log) == 411
    code, out, err = _run(["excite", "--episodes", "1", "--quiet", "--out", str(tmp_path / "b"),
                           "--link-delay-ms", "4"], capsys)
    assert code == 0 and err == "" and out.startswith("wrote ")
    # sysid on that short log: its iterations run (a bar), then the replay's comparison
    # refuses one episode; --quiet: the same without the bar (the default's bar: in
    # test_experiments_library's excite-then-sysid test)
    sysid = ["sysid", str(tmp_path / "a" / "excitation.csv"), "--max-iters", "1", "--quiet"]
    code, out, err = _run([*sysid, "--out", str(tmp_path / "s")], capsys)
    assert code == 2 and "%|" not in err and len(err.strip().splitlines()) == 1, err
    assert "too short" in err and (tmp_path / "s" / "optimizer.log").exists()


def _bar_argv(name: str, tmp_path: Path) -> list[str]:
    """The smallest run of command ``name`` (a few seconds), into ``tmp_path``."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    out = ["--out", str(tmp_path / "out")]
    if name == "ellipse":  # P, PD, PID on one robot, over the cores: a bar of cases
        return ["ellipse", "--robot", "original", "--periods", "0.02",
                "--control-period-ms", "5", *out]
    if name == "validate-dynamics":
        return ["validate-dynamics", "--duration", "0.1", *out]
    if name == "force-check":
        return ["force-check", "--poses", "1", *out]
    if name == "guidance":  # two runs over two processes
        return ["guidance", "--robot", "original", "--mode", "guidance", "--mode",
                "transparent", "--targets", "1", "--no-run-logs", "--workers", "2", *out]
    if name == "tune":
        return ["tune", "--maxfev", "2", "--segments", "1", "--segment-duration", "0.1",
                "--heldout-duration", "0.1", "--ellipse-duration", "0", "--workers", "1", *out]
    if name == "optimize":
        grid = tmp_path / "g.toml"
        grid.write_text("a = [130]\nb = [140]\nd = [30]\nr = [90]\npv0 = [50]\nz = [100]\n")
        cloud = tmp_path / "c.npz"
        assert main(["cloud", "generate", str(cloud), "--poses", "300", "--patients", "2"]) == 0
        return ["optimize", "--grid", str(grid), "--cloud", str(cloud), "--coverage", "50",
                "--top-k", "1", "--maxiter", "1", "--no-workspace", "--refine", "0",
                "--mode", "faithful", *out]
    if name == "design":
        return ["design", "--designs", "20", "--pop", "10", "--focus", "0", "--no-robustness",
                "--workspace-spacing", "20", *out]
    raise AssertionError(name)


#: command -> the tqdm bar's name
BARS = {"ellipse": "ellipse", "validate-dynamics": "validate-dynamics",
        "force-check": "force-check", "guidance": "guidance", "tune": "tune original",
        "optimize": "g (faithful)", "design": "NSGA-II"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "design"
                                  else n for n in BARS])  # design: 50 s a run
def test_long_jobs_show_a_progress_bar_unless_quiet(name, tmp_path, capsys):
    """The default run draws a tqdm bar on stderr; --quiet draws none."""
    code, out, err = _run(_bar_argv(name, tmp_path / "a"), capsys)
    assert code in (0, 1), err  # 1: a run that FAILED on these tiny settings still ran
    assert re.search(rf"{re.escape(BARS[name])}: +\d+%\|", err), err
    code, out, err = _run([*_bar_argv(name, tmp_path / "b"), "--quiet"], capsys)
    assert code in (0, 1), err
    assert "%|" not in err, err


def test_working_mode_script_shows_a_progress_bar_unless_quiet(capsys):
    """experiments/working_mode.py (a script, not a command): a bar of the designs on stderr,
    the table on stdout; --quiet: no bar."""
    from repo_scripts import load

    script = load("experiments/working_mode.py")
    tiny = ["--random", "0", "--drops", "1", "--drop-s", "0.05", "--pwm-runs", "1",
            "--pwm-s", "0.05"]
    assert script.main(tiny) == 0
    out, err = capsys.readouterr()
    assert re.search(r"working-mode: +100%\|", err), err
    assert "never the other assembly mode: met" in out
    assert script.main([*tiny, "--quiet"]) == 0
    assert "%|" not in capsys.readouterr().err
