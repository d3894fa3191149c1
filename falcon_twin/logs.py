"""One run-log format for every backend (simulator, serial hardware, emulated board).

A run log is a CSV text file, written incrementally:

.. code-block:: text

    # falcon-twin run log v1
    # meta: {"backend": "sim", "firmware_version": null, "code_revision": "...", ...}
    time,mode,cmd_0,cmd_1,cmd_2,counts_0,...,status
    0.001,0,0.12,...

* Line 1 names the format and its version. Line 2 holds the metadata as one line of JSON: the
  backend, firmware version, code revision, controller gains, anything the caller adds, and the
  robot parameters in SI (``params``) so the log alone rebuilds the model.
* Then one header row and one row per control period. Columns (SI units; NaN where a value
  does not exist, e.g. the true position on hardware):

  =====================  ==================================================================
  column                 meaning
  =====================  ==================================================================
  ``time``               s, backend clock
  ``mode``               command mode: 0 = PWM duty, 1 = joint velocity setpoint (rad/s)
  ``cmd_i``              the command applied to motor i (after clipping)
  ``counts_i``           raw encoder counts of motor i
  ``theta1_i``           rad, actuated angle from the counts
  ``theta1_dot_i``       rad/s, velocity estimate from the counts
  ``x_est, y_est, z_est``  m, platform position estimated from the measured angles (FK)
  ``x_ref, y_ref, z_ref``  m, the reference position
  ``x_true, ...``        m, true platform position (simulator only)
  ``theta1_true_i``      rad, true actuated angle (simulator only)
  ``status``             fault / status bits of the backend
  ``host_time``          s, the clock of the host when it read the row and decided on it
                         (the co-simulation's emulated time; NaN where the host's clock is
                         not the plant's, e.g. hardware; the simulator decides at ``time``).
                         Logs written before this column load with it NaN.
  =====================  ==================================================================

* Rows are buffered and flushed every ``buffer_rows`` rows (and on close), so a crash or Ctrl-C
  loses at most the last buffer.
* Metadata known only after rows were written (the perforations of a guidance run) follows
  the rows as ``# meta+: {...}`` lines (:meth:`RunLogWriter.add_meta`), merged into ``meta``
  on load; CSV readers skip them as comments.

* Numbers are written with 10 significant digits (relative error at most 5e-10: 0.1 nm on a
  position within 0.2 m, 50 ns on a clock under 100 s); integral values as integers.
* A path ending in ``.gz`` (``run.csv.gz``) is written gzip-compressed, the same text inside
  (gzip level 6: about 29 % of the size); each flush is a gzip sync point, so a crash still
  loses at most the last buffer. The experiments that keep their logs write ``.csv.gz``.

Reading: ``RunLog.load(path)`` (``.csv`` or ``.csv.gz``; given ``run.csv`` that is missing, it
reads ``run.csv.gz``); or directly ``numpy.genfromtxt(path, delimiter=",", names=True,
skip_header=2)`` and ``pandas.read_csv(path, comment="#")``, both of which read ``.gz`` too;
on the command line ``zcat run.csv.gz | less``.
"""

from __future__ import annotations

import gzip
import json
import math
import subprocess
import warnings
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from falcon_twin import __version__, resources
from falcon_twin.params import FalconParams

__all__ = ["COLUMNS", "FORMAT_LINE", "RunLog", "RunLogWriter", "TruncatedLogWarning",
           "code_revision", "read_text"]

FORMAT_LINE = "# falcon-twin run log v1"
META_AFTER = "# meta+: "  # metadata after rows (RunLogWriter.add_meta)
MODES = {"pwm": 0, "velocity": 1}


def _legs(name: str) -> list[str]:
    return [f"{name}_{i}" for i in range(3)]


COLUMNS: list[str] = [
    "time",
    "mode",
    *_legs("cmd"),
    *_legs("counts"),
    *_legs("theta1"),
    *_legs("theta1_dot"),
    "x_est", "y_est", "z_est",
    "x_ref", "y_ref", "z_ref",
    "x_true", "y_true", "z_true",
    *_legs("theta1_true"),
    "status",
    "host_time",
]


def code_revision() -> str:
    """The git revision of the checkout that wrote the log; an installed package (no
    checkout, :func:`falcon_twin.resources.checkout_root`) gives its version,
    ``falcon_twin-<version>``; "unknown" when git fails."""
    root = resources.checkout_root()
    if root is None:
        return f"falcon_twin-{__version__}"
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            capture_output=True, text=True, timeout=5, cwd=root,
        )
        rev = out.stdout.strip()
        if out.returncode == 0 and rev:
            dirty = subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                capture_output=True, text=True, timeout=5, cwd=root,
            ).stdout.strip()
            return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def _params_to_json(params: FalconParams) -> dict:
    d = asdict(params)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _vec(value, n: int = 3) -> list[float]:
    if value is None:
        return [math.nan] * n
    if type(value) is np.ndarray and value.shape == (n,) and value.dtype.kind in "fiu":
        return value.tolist()  # the control loop's case (ints write as the floats would)
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"expected {n} values, got shape {np.shape(value)}")
    return arr.tolist()


class RunLogWriter:
    """Writes a run log row by row; use as a context manager.

    Parameters
    ----------
    path : the CSV file to create (parent folders are created); ending in ``.gz``, written
        gzip-compressed.
    params : the robot parameters, stored in the metadata.
    backend : "sim", "serial", "hil", ... (metadata).
    buffer_rows : rows kept in memory before a flush to disk.
    **meta : anything JSON-serialisable (firmware_version, gains, experiment, ...).
    """

    def __init__(self, path, params: FalconParams, *, backend: str, buffer_rows: int = 200,
                 **meta) -> None:
        if buffer_rows < 1:
            raise ValueError(f"buffer_rows must be >= 1, got {buffer_rows!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.buffer_rows = int(buffer_rows)
        self._rows: list[str] = []
        self.rows_written = 0
        header = {
            "backend": backend,
            "firmware_version": meta.pop("firmware_version", None),
            "code_revision": meta.pop("code_revision", code_revision()),
            "params": _params_to_json(params),
            **meta,
        }
        if self.path.suffix == ".gz":
            # text mode over GzipFile: flush() is a zlib sync flush, readable up to there
            # level 1: a third of the text's size at a fifth of level 6's CPU time (which
            # cost more than the simulation of the logged periods)
            self._file = gzip.open(self.path, "wt", encoding="utf-8", compresslevel=6)
        else:
            self._file = self.path.open("w", encoding="utf-8")
        self._file.write(FORMAT_LINE + "\n")
        self._file.write("# meta: " + json.dumps(header, default=_json_default) + "\n")
        self._file.write(",".join(COLUMNS) + "\n")
        self._file.flush()

    def append(self, *, time: float, mode: str, command, counts, theta1, theta1_dot,
               xyz_estimate=None, reference=None, xyz_true=None, theta1_true=None,
               status: int = 0, host_time: float = math.nan) -> None:
        """Add one row (SI units; None where a value does not exist)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
        values = [
            float(time), MODES[mode], *_vec(command), *_vec(counts), *_vec(theta1),
            *_vec(theta1_dot), *_vec(xyz_estimate), *_vec(reference), *_vec(xyz_true),
            *_vec(theta1_true), int(status), float(host_time),
        ]
        self._rows.append(_fmt_row(values))
        if len(self._rows) >= self.buffer_rows:
            self.flush()

    def record(self, state, *, reference=None, xyz_estimate=None) -> None:
        """Add one row from a backend :class:`~falcon_twin.backends.State`."""
        cmd = state.command
        self.append(
            time=state.time,
            mode=cmd.mode if cmd is not None else "pwm",
            command=cmd.value if cmd is not None else np.zeros(3),
            counts=state.counts,
            theta1=state.theta1,
            theta1_dot=state.theta1_dot,
            xyz_estimate=xyz_estimate,
            reference=reference,
            xyz_true=state.platform_xyz,
            theta1_true=state.true_theta1,
            status=state.status,
            host_time=state.extra.get("host_time", math.nan),
        )

    def add_meta(self, **meta) -> None:
        """Metadata known only now (events of the run): a ``# meta+:`` line after the rows
        so far; :meth:`RunLog.load` merges it into ``meta``."""
        self.flush()
        self._file.write(META_AFTER + json.dumps(meta, default=_json_default) + "\n")
        self._file.flush()

    def flush(self) -> None:
        if self._rows:
            self._file.write("\n".join(self._rows) + "\n")
            self.rows_written += len(self._rows)
            self._rows.clear()
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self.flush()
            self._file.close()

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_ROW_FORMATS: dict[int, str] = {}


def _fmt_row(values: list) -> str:
    """``",".join(_fmt(v) for v in values)`` in one C-level ``%`` format: ``%.10g`` writes
    what :func:`_fmt` writes except ``-0`` (``_fmt``: ``0``) and integral values of 1e10 or
    more (``_fmt``: all digits below 1e15), which take the value-by-value path."""
    fmt = _ROW_FORMATS.get(len(values))
    if fmt is None:
        fmt = _ROW_FORMATS[len(values)] = ",".join(["%.10g"] * len(values))
    row = fmt % tuple(values)
    if "e+1" in row or ",-0," in f",{row},":
        return ",".join(_fmt(v) for v in values)
    return row


def _fmt(v) -> str:
    if isinstance(v, int):
        return str(v)
    v = float(v)
    if math.isnan(v):
        return "nan"
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return format(v, ".10g")


def read_text(path) -> str:
    """The text of a run log, plain or gzip-compressed (told by its first bytes, not its name).
    A gzip stream cut short (a crash mid-write) gives the text up to its last flush. A file that
    is not text (binary data, corrupt gzip) raises ``ValueError`` naming the file and line."""
    path = Path(path)
    raw = path.read_bytes()
    if raw[:2] != b"\x1f\x8b":
        return _decode(raw, path)
    out, d = [], zlib.decompressobj(wbits=31)
    try:
        while raw:
            out.append(d.decompress(raw))
            if not d.eof:  # ended early: what the last sync flush made readable
                out.append(d.flush())
                break
            raw = d.unused_data  # several members (appended gzip streams)
            d = zlib.decompressobj(wbits=31)
    except zlib.error as exc:
        text = _decode(b"".join(out), path, errors="replace")
        raise ValueError(f"{path}: corrupt gzip data after line {text.count(chr(10))} of the "
                         f"log ({exc})") from None
    return _decode(b"".join(out), path)


def _decode(raw: bytes, path: Path, errors: str = "strict") -> str:
    try:
        return raw.decode("utf-8", errors=errors)
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ValueError(f"{path}: not a text run log: binary data at line {line} (byte "
                         f"{exc.start})") from None


class TruncatedLogWarning(UserWarning):
    """A run log whose last row was cut short (a crash mid-write): the row is dropped."""


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"run-log metadata value {obj!r} is not JSON-serialisable")


@dataclass(frozen=True)
class RunLog:
    """A loaded run log: ``meta`` (dict), ``params`` and ``data`` (structured array)."""

    path: Path
    meta: dict
    params: FalconParams
    data: np.ndarray

    @classmethod
    def load(cls, path) -> RunLog:
        """Read a run log (``.csv`` or ``.csv.gz``, see the module docstring); a truncated
        last line (crash mid-write) is dropped, counted in ``meta["truncated_rows"]`` and
        reported by a :class:`TruncatedLogWarning` naming the file and line; anything else
        malformed (binary data, a short or non-numeric row) raises ``ValueError`` naming the
        file, the row and its line."""
        path = Path(path)
        packed = path.with_name(path.name + ".gz")
        if not path.is_file() and path.suffix != ".gz" and packed.is_file():
            path = packed
        if not path.is_file():
            raise FileNotFoundError(f"run log {path} does not exist")
        first, second, header, body = (read_text(path).split("\n", 3) + ["", "", ""])[:4]
        if first != FORMAT_LINE:
            raise ValueError(f"{path}: not a falcon-twin run log (first line {first[:60]!r})")
        if not second.startswith("# meta: "):
            raise ValueError(f"{path}: line 2 must hold the metadata ('# meta: {{...}}')")
        try:
            meta = json.loads(second[len("# meta: "):])
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: metadata is not valid JSON: {exc}") from None
        names = header.split(",")
        if names not in (COLUMNS, COLUMNS[:-1]):  # before host_time: COLUMNS[:-1]
            raise ValueError(f"{path}: unexpected columns {header[:80]!r}...")
        # (file line number, text) of the rows; the body starts on line 4
        raw = [(n, ln) for n, ln in enumerate(body.split("\n"), start=4) if ln]
        lines = [(n, ln) for n, ln in raw if not ln.startswith("#")]
        for n, ln in raw:
            if ln.startswith(META_AFTER):
                try:
                    meta.update(json.loads(ln[len(META_AFTER):]))
                except json.JSONDecodeError:
                    if (n, ln) != raw[-1]:
                        raise ValueError(f"{path}: line {n}: metadata is not valid JSON"
                                         ) from None
                    warnings.warn(f"{path}: the metadata of the last line ({n}) was cut short "
                                  "(a crash mid-write?); ignored", TruncatedLogWarning,
                                  stacklevel=2)
        cut = not body.endswith("\n") and raw[-1] is lines[-1] if lines else False
        truncated = 0
        if lines and (len(lines[-1][1].split(",")) != len(names) or cut):
            n, last = lines.pop()
            truncated = 1
            warnings.warn(f"{path}: the last row (line {n}, {len(last.split(','))} of "
                          f"{len(names)} fields) was cut short (a crash mid-write?); dropped, "
                          f"{len(lines)} rows read", TruncatedLogWarning, stacklevel=2)
        rows = np.full((len(lines), len(COLUMNS)), np.nan)
        for k, (n, line) in enumerate(lines):
            parts = line.split(",")
            if len(parts) != len(names):
                raise ValueError(f"{path}: row {k + 1} (line {n}) has {len(parts)} fields, "
                                 f"expected {len(names)}")
            try:
                rows[k, :len(names)] = [float(p) for p in parts]
            except ValueError:
                raise ValueError(f"{path}: row {k + 1} (line {n}) holds a non-number: "
                                 f"{line[:80]!r}") from None
        data = np.rec.fromarrays(rows.T, names=COLUMNS) if len(lines) else np.recarray(
            0, dtype=[(c, float) for c in COLUMNS]
        )
        meta["truncated_rows"] = truncated
        p = dict(meta.get("params") or {})
        params = FalconParams(**p) if p else FalconParams.preset("original")
        return cls(path, meta, params, data)

    def _stack(self, name: str) -> np.ndarray:
        return np.stack([self.data[f"{name}_{i}"] for i in range(3)], axis=-1)

    def _xyz(self, suffix: str) -> np.ndarray:
        return np.stack([self.data[f"{a}_{suffix}"] for a in "xyz"], axis=-1)

    @property
    def time(self) -> np.ndarray:
        return np.asarray(self.data["time"])

    @property
    def command(self) -> np.ndarray:
        return self._stack("cmd")

    @property
    def counts(self) -> np.ndarray:
        return self._stack("counts")

    @property
    def theta1(self) -> np.ndarray:
        return self._stack("theta1")

    @property
    def theta1_dot(self) -> np.ndarray:
        return self._stack("theta1_dot")

    @property
    def host_time(self) -> np.ndarray:
        """s per row: when the host read it (NaN: not logged, or not the plant's clock)."""
        return np.asarray(self.data["host_time"])

    @property
    def theta1_true(self) -> np.ndarray:
        return self._stack("theta1_true")

    @property
    def xyz_estimate(self) -> np.ndarray:
        return self._xyz("est")

    @property
    def reference(self) -> np.ndarray:
        return self._xyz("ref")

    @property
    def xyz_true(self) -> np.ndarray:
        return self._xyz("true")

    @property
    def backend(self) -> str:
        return str(self.meta.get("backend"))

    def __len__(self) -> int:
        return len(self.data)
