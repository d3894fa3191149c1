"""``falcon-twin hardware check`` against the emulated board."""

from __future__ import annotations

import re

from falcon_twin import protocol as P
from falcon_twin.cli import main


def test_hardware_check_on_the_emulator_reports_versions_counters_and_motors(capsys):
    assert main(["hardware", "check", "--emulator", "--duration", "0.3"]) == 0
    out = capsys.readouterr().out
    assert re.search(rf"firmware \d+\.\d+\.\d+, protocol {P.VERSION}, 3 motors", out), out
    assert re.search(r"errors: crc 0, length 0, truncated 0", out), out
    assert len(re.findall(r"motor [123]: setpoint [+-]60 deg/s, .* ok", out)) == 6, out


def test_hardware_check_names_a_missing_port(capsys):
    assert main(["hardware", "check", "--port", "/dev/no-such-board", "--no-motors"]) == 2
    assert "cannot open serial port '/dev/no-such-board'" in capsys.readouterr().err
