"""The firmware's native side, run from pytest so the results reach the suite's summary:
the doctest suite of the portable core under ASan + UBSan, a bounded libFuzzer run of the
parser and controller, and the AVR build with its flash/RAM gate."""

from __future__ import annotations

import re
import subprocess

import pytest

from falcon_twin.backends.emulator import BUILD_DIR, FIRMWARE_DIR, ensure_built, run_make

BUILD = BUILD_DIR


def make(*targets: str, check: bool = True, **variables) -> subprocess.CompletedProcess:
    proc = run_make(*targets, **variables)
    if check and proc.returncode != 0:
        pytest.fail(f"make {' '.join(targets)} failed ({proc.returncode}):\n{proc.stdout}\n"
                    f"{proc.stderr}")
    return proc


def test_native_core_unit_tests_pass_under_sanitizers():
    make("build/test_core")
    proc = subprocess.run([str(BUILD / "test_core"), "--no-colors"], capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    summary = re.search(r"test cases:\s*(\d+)\s*\|\s*(\d+) passed\s*\|\s*(\d+) failed", out)
    assert summary, f"no doctest summary in the output:\n{out}"
    total, passed, failed = map(int, summary.groups())
    failing = re.findall(r"TEST CASE:\s*(.+)", out)
    assert proc.returncode == 0 and failed == 0, (
        f"{failed} of {total} native test cases failed: {failing}\n{out}")
    assert total >= 20 and passed == total


def test_parser_survives_bounded_libfuzzer_run(tmp_path):
    # clang (with libFuzzer) comes from scripts/system-deps.sh; a missing one fails here
    make("build/fuzz_parser")
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    proc = subprocess.run(
        [str(BUILD / "fuzz_parser"), "-runs=120000", "-max_total_time=20", "-seed=7",
         "-max_len=512", str(corpus), str(FIRMWARE_DIR / "tests" / "fuzz_seeds")],
        capture_output=True, text=True, timeout=120)
    log = proc.stderr[-4000:]
    assert proc.returncode == 0, f"the fuzzer found a failure:\n{log}"
    assert re.search(r"Done \d+ runs", proc.stderr), log
    cov = re.findall(r"cov: (\d+)", proc.stderr)
    assert cov and int(cov[-1]) > 150, f"coverage suspiciously low:\n{log}"


def test_firmware_builds_and_fits_the_uno():
    ensure_built()
    proc = make("size")
    m = re.search(r"flash (\d+) / (\d+) B \((\d+)%\), RAM (\d+) / (\d+) B \((\d+)%\)", proc.stdout)
    assert m, proc.stdout
    flash, flash_max, _, ram, ram_max, _ = map(int, m.groups())
    assert 0 < flash <= 0.9 * flash_max
    assert 0 < ram <= 0.9 * ram_max
    for elf in ("falcon_fw.elf", "falcon_fw_115200.elf", "falcon_fw.hex", "falcon_sim"):
        assert (BUILD / elf).exists(), elf


def test_size_gate_fails_the_build_above_its_limit():
    ensure_built()
    proc = make("size", check=False, LIMIT_PCT=5)
    assert proc.returncode != 0
    assert "above 5%" in proc.stdout + proc.stderr


def test_upload_target_runs_avrdude_for_an_uno_and_needs_a_port():
    # no board here: check the command it would run, and the refusal without PORT
    ensure_built()
    dry = make("-n", "upload", PORT="/dev/ttyACM0")
    assert ("avrdude -p atmega328p -c arduino -P /dev/ttyACM0 -b 115200 -D "
            "-U flash:w:build/falcon_fw.hex:i") in dry.stdout
    proc = make("upload", check=False)
    assert proc.returncode != 0 and "usage: make upload PORT=" in proc.stdout
