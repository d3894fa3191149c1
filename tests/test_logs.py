import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd  # the dev extra installs it: the logs must read in pandas
import pytest

from falcon_twin import FalconParams
from falcon_twin.logs import COLUMNS, RunLog, RunLogWriter, TruncatedLogWarning


def _write(path, n, params, **kw):
    with RunLogWriter(path, params, backend="sim", gains={"kp": [1.0, 2.0, 3.0]}, **kw) as log:
        for k in range(n):
            t = 0.001 * k
            log.append(time=t, mode="pwm", command=[0.1, -0.2, 0.3], counts=[k, -k, 2 * k],
                       theta1=[t, 2 * t, 3 * t], theta1_dot=[1.0, 2.0, 3.0],
                       xyz_estimate=[0.0, 0.0, 0.1 + t], reference=[0.0, 0.0, 0.1],
                       xyz_true=None if k % 2 else [0.0, 0.0, 0.1], status=k % 4)
    return path


def test_round_trip_with_metadata_and_params(tmp_path):
    params = FalconParams.preset("optimized")
    path = _write(tmp_path / "run.csv", 50, params, firmware_version="1.2")
    log = RunLog.load(path)
    assert len(log) == 50 and log.backend == "sim"
    assert log.params == params and log.params.name == "optimized"
    assert log.meta["firmware_version"] == "1.2" and log.meta["gains"]["kp"] == [1.0, 2.0, 3.0]
    assert log.meta["code_revision"]
    np.testing.assert_array_equal(log.counts[:, 2], 2 * np.arange(50))
    np.testing.assert_allclose(log.theta1[:, 1], 2 * log.time)
    assert np.isnan(log.xyz_true[1]).all() and log.xyz_true[0, 2] == 0.1
    assert np.isnan(log.theta1_true).all()


def test_readable_with_numpy_and_pandas(tmp_path):
    path = _write(tmp_path / "run.csv", 20, FalconParams.preset("original"))
    arr = np.genfromtxt(path, delimiter=",", names=True, skip_header=2)
    assert list(arr.dtype.names) == COLUMNS and arr["counts_0"][-1] == 19
    df = pd.read_csv(path, comment="#")
    assert list(df.columns) == COLUMNS and len(df) == 20


def test_a_crash_loses_at_most_the_last_buffer(tmp_path):
    path = tmp_path / "crash.csv"
    script = textwrap.dedent(f"""
        import os
        from falcon_twin import FalconParams
        from falcon_twin.logs import RunLogWriter
        log = RunLogWriter({str(path)!r}, FalconParams(), backend="sim", buffer_rows=100)
        for k in range(1057):
            log.append(time=k * 1e-3, mode="velocity", command=[0, 0, 0], counts=[k, 0, 0],
                       theta1=[0, 0, 0], theta1_dot=[0, 0, 0])
        os._exit(1)  # no close, no flush: a crash
    """)
    subprocess.run([sys.executable, "-c", script], check=False)
    log = RunLog.load(path)
    assert 1057 - 100 <= len(log) <= 1057
    np.testing.assert_array_equal(log.counts[:, 0], np.arange(len(log)))


def test_truncated_last_line_is_dropped_and_counted(tmp_path):
    path = _write(tmp_path / "run.csv", 10, FalconParams())
    text = path.read_text()
    path.write_text(text[: text.rstrip("\n").rfind(",")])  # cut the last row mid-way
    with pytest.warns(TruncatedLogWarning, match=r"run.csv: the last row \(line 13, 2\d of "
                      r"\d+ fields\) was cut short"):
        log = RunLog.load(path)
    assert len(log) == 9 and log.meta["truncated_rows"] == 1


def test_a_binary_or_corrupt_file_names_its_file_and_line(tmp_path):
    path = _write(tmp_path / "run.csv", 10, FalconParams())
    raw = path.read_bytes()
    at = raw.index(b"\n", raw.index(b"\ntime,") + 1) + 1  # the first data row, line 4
    (tmp_path / "bin.csv").write_bytes(raw[:at] + b"\xff\xfe\x00\x89PNG" + raw[at:])
    with pytest.raises(ValueError, match=r"bin.csv: not a text run log: binary data at line 4"):
        RunLog.load(tmp_path / "bin.csv")
    packed = _write(tmp_path / "run.csv.gz", 300, FalconParams()).read_bytes()
    (tmp_path / "bad.csv.gz").write_bytes(packed[:200] + bytes(64) + packed[264:])
    with pytest.raises(ValueError, match=r"bad.csv.gz: corrupt gzip data after line \d+"):
        RunLog.load(tmp_path / "bad.csv.gz")
    lines = path.read_text().splitlines()
    lines[6] = lines[6][:20]  # a short row that is not the last: an error, not a drop
    (tmp_path / "short.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"short.csv: row 4 \(line 7\) has 5 fields, expected 28"):
        RunLog.load(tmp_path / "short.csv")


def test_bad_logs_are_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RunLog.load(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n1,2\n")
    with pytest.raises(ValueError, match="not a falcon-twin run log"):
        RunLog.load(bad)
    path = _write(tmp_path / "run.csv", 3, FalconParams())
    lines = path.read_text().splitlines()
    lines[4] = lines[4].replace("0.1", "zz", 1)
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"bad.csv: row 2 \(line 5\) holds a non-number"):
        RunLog.load(bad)
    with pytest.raises(ValueError, match="mode must be one of"):
        RunLogWriter(tmp_path / "x.csv", FalconParams(), backend="sim").append(
            time=0, mode="torque", command=[0, 0, 0], counts=[0, 0, 0], theta1=[0, 0, 0],
            theta1_dot=[0, 0, 0])


def test_gzip_log_reads_like_the_plain_one(tmp_path):
    params = FalconParams.preset("optimized")
    plain = RunLog.load(_write(tmp_path / "run.csv", 500, params))
    packed_path = _write(tmp_path / "run2.csv.gz", 500, params)
    assert packed_path.read_bytes()[:2] == b"\x1f\x8b"  # really gzip
    packed = RunLog.load(packed_path)
    assert packed.params == params and packed.meta["gains"]["kp"] == [1.0, 2.0, 3.0]
    for name in COLUMNS:
        np.testing.assert_array_equal(packed.data[name], plain.data[name])
    assert packed_path.stat().st_size < 0.5 * (tmp_path / "run.csv").stat().st_size
    # a missing .csv resolves to its .csv.gz (names written before the logs were compressed)
    assert len(RunLog.load(tmp_path / "run2.csv")) == 500
    # numpy and pandas read the compressed file directly
    arr = np.genfromtxt(packed_path, delimiter=",", names=True, skip_header=2)
    assert list(arr.dtype.names) == COLUMNS and arr["counts_0"][-1] == 499
    assert len(pd.read_csv(packed_path, comment="#")) == 500


def test_ten_significant_digits_and_integers_exact(tmp_path):
    path = tmp_path / "digits.csv"
    with RunLogWriter(path, FalconParams(), backend="sim") as w:
        w.append(time=1234.56789012345, mode="pwm", command=[0.1, -1 / 3, 2.0],
                 counts=[123456789, -7, 0], theta1=[np.pi, 0, 0], theta1_dot=[0, 0, 0])
    log = RunLog.load(path)
    np.testing.assert_array_equal(log.counts[0], [123456789, -7, 0])
    np.testing.assert_allclose(log.time[0], 1234.56789012345, rtol=5e-10)
    np.testing.assert_allclose(log.theta1[0, 0], np.pi, rtol=5e-10)
    assert log.theta1[0, 0] != np.pi  # really 10 digits, not the full repr
    row = path.read_text().splitlines()[3].split(",")
    assert row[COLUMNS.index("counts_0")] == "123456789" and row[COLUMNS.index("cmd_2")] == "2"


def test_a_crash_of_a_gzip_log_loses_at_most_the_last_buffer(tmp_path):
    path = tmp_path / "crash.csv.gz"
    script = textwrap.dedent(f"""
        import os
        from falcon_twin import FalconParams
        from falcon_twin.logs import RunLogWriter
        log = RunLogWriter({str(path)!r}, FalconParams(), backend="sim", buffer_rows=100)
        for k in range(1057):
            log.append(time=k * 1e-3, mode="velocity", command=[0, 0, 0], counts=[k, 0, 0],
                       theta1=[0, 0, 0], theta1_dot=[0, 0, 0])
        os._exit(1)  # no close: the gzip stream has no end
    """)
    subprocess.run([sys.executable, "-c", script], check=False)
    log = RunLog.load(path)
    assert 1057 - 100 <= len(log) < 1057
    np.testing.assert_array_equal(log.counts[:, 0], np.arange(len(log)))
