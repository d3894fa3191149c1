"""Tracked probe poses (a "point cloud" of biopsies, thesis section 2) and their file formats.

A :class:`PoseCloud` holds, per tracker frame, the time, the marker position and the probe
orientation quaternion, and the patient it belongs to. Positions are metres inside; files
are millimetres because trackers (NDI Polaris) export millimetres.

File formats
------------
CSV (``.csv``), one header line, one pose per row, comma separated:

=============  ========================================================================
column         meaning
=============  ========================================================================
``time``       seconds (any origin); required
``x_mm``       marker position in the tracker frame, millimetres; ``x``, ``y``, ``z``
``y_mm``       are accepted as the same columns
``z_mm``
``eta``        quaternion scalar part; ``q = [eta, eps_x, eps_y, eps_z]`` (eq 1-4)
``eps_x``      quaternion vector part (``qx, qy, qz`` and ``q0`` for ``eta`` accepted)
``eps_y``
``eps_z``
``patient``    optional integer patient id (default 0)
=============  ========================================================================

Comment lines start with ``#``; ``# synthetic`` marks a synthetic cloud.

NPZ (``.npz``): arrays ``time (N,)``, ``position_mm (N, 3)``, ``quaternion (N, 4)``
(scalar first), optional ``patient (N,)``, optional scalar ``synthetic`` and ``description``.

Every row is checked; bad rows are all reported (row number, column, value) in one
:class:`CloudFormatError`. No row is dropped silently.

Time order: within a patient, rows are expected in increasing time. A row whose time equals
(duplicated) or is below (decreasing) that of the patient's previous row is reported by row
(:func:`time_order_issues`): :func:`load_cloud` warns (:class:`CloudTimeWarning`) and keeps
the list on the cloud (``PoseCloud.time_issues``), or refuses the file with ``strict=True``.
The rows are kept as they are (positions and orientations do not depend on time order).
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = ["CloudFormatError", "CloudTimeWarning", "PoseCloud", "load_cloud", "save_cloud",
           "time_order_issues", "QUAT_NORM_TOL"]

#: a quaternion is accepted as unit when | ||q|| - 1 | <= this (tracker exports round to
#: 4-6 digits); accepted quaternions are then normalised.
QUAT_NORM_TOL = 1e-3

_MM = 1e-3
_ALIASES = {
    "time": ("time", "t", "time_s"),
    "x_mm": ("x_mm", "x"),
    "y_mm": ("y_mm", "y"),
    "z_mm": ("z_mm", "z"),
    "eta": ("eta", "q0", "qw"),
    "eps_x": ("eps_x", "qx"),
    "eps_y": ("eps_y", "qy"),
    "eps_z": ("eps_z", "qz"),
}
_MAX_REPORTED = 20


class CloudFormatError(ValueError):
    """A pose file or array is malformed; the message lists every bad row (up to 20)."""


class CloudTimeWarning(UserWarning):
    """Rows with a duplicated or decreasing time within a patient (listed in the message)."""


@dataclass(frozen=True)
class PoseCloud:
    """Probe poses: ``time (N,)`` s, ``position (N, 3)`` m, ``quaternion (N, 4)`` unit,
    scalar first, ``patient (N,)`` int. ``synthetic`` is True for generated clouds."""

    time: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    patient: np.ndarray
    synthetic: bool = False
    description: str = field(default="", compare=False)
    #: rows whose time is duplicated or decreasing within their patient, one message each
    #: (:func:`time_order_issues`; filled by :func:`load_cloud` with file line numbers)
    time_issues: tuple[str, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=float)
        p = np.asarray(self.position, dtype=float)
        q = np.asarray(self.quaternion, dtype=float)
        pat = np.asarray(self.patient)
        n = len(t)
        if t.shape != (n,) or p.shape != (n, 3) or q.shape != (n, 4) or pat.shape != (n,):
            raise CloudFormatError(
                "PoseCloud needs time (N,), position (N, 3), quaternion (N, 4), patient (N,); "
                f"got {t.shape}, {p.shape}, {q.shape}, {pat.shape}"
            )
        if n == 0:
            raise CloudFormatError("PoseCloud is empty: no poses")
        errors = _row_errors(t, p, q, pat, first_row=0, label="index")
        if errors:
            raise CloudFormatError(_summarise("PoseCloud", errors, n))
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        for name, value in (("time", t), ("position", p), ("quaternion", q),
                            ("patient", pat.astype(np.int64))):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.time)

    @property
    def patients(self) -> np.ndarray:
        """Sorted distinct patient ids."""
        return np.unique(self.patient)

    def select(self, patient: int) -> PoseCloud:
        """The poses of one patient; raises ``ValueError`` for an unknown id."""
        mask = self.patient == patient
        if not mask.any():
            raise ValueError(
                f"patient {patient!r} not in the cloud; patients: {self.patients.tolist()}"
            )
        return PoseCloud(self.time[mask], self.position[mask], self.quaternion[mask],
                         self.patient[mask], self.synthetic, self.description)

    def label(self) -> str:
        """A one-line description for plots and reports, saying when the cloud is synthetic."""
        kind = "SYNTHETIC cloud" if self.synthetic else "tracked cloud"
        extra = f" ({self.description})" if self.description else ""
        return f"{kind}: {len(self)} poses, {len(self.patients)} patients{extra}"


def _row_errors(t, p, q, pat, *, first_row: int, label: str) -> list[str]:
    errors: list[str] = []
    bad_t = ~np.isfinite(t)
    bad_p = ~np.all(np.isfinite(p), axis=1)
    finite_q = np.all(np.isfinite(q), axis=1)
    norm = np.linalg.norm(np.where(finite_q[:, None], q, 0.0), axis=1)
    bad_n = finite_q & (np.abs(norm - 1.0) > QUAT_NORM_TOL)
    try:
        pat_f = pat.astype(float)
        bad_pat = ~np.isfinite(pat_f) | (pat_f != np.round(pat_f))
    except (TypeError, ValueError):
        bad_pat = np.ones(len(t), dtype=bool)
    for i in np.flatnonzero(bad_t | bad_p | ~finite_q | bad_n | bad_pat):
        row = f"{label} {i + first_row}"
        if bad_t[i]:
            errors.append(f"{row}: time is {t[i]!r}")
        if bad_p[i]:
            errors.append(f"{row}: position {p[i].tolist()} is not finite")
        if not finite_q[i]:
            errors.append(f"{row}: quaternion {q[i].tolist()} is not finite (NaN or inf)")
        elif bad_n[i]:
            errors.append(
                f"{row}: quaternion {q[i].tolist()} has norm {norm[i]:.6g}, not 1 "
                f"(tolerance {QUAT_NORM_TOL})"
            )
        if bad_pat[i]:
            errors.append(f"{row}: patient {pat[i]!r} is not an integer")
    return errors


def time_order_issues(time, patient, *, labels=None) -> list[str]:
    """Rows whose time is not above that of the previous row of the same patient.

    ``time (N,)`` s and ``patient (N,)`` in file order; ``labels`` names each row in the
    messages (default ``"row i"``). One message per offending row, in row order, e.g.
    ``"line 12: patient 3 time 4.2 s duplicates line 11"`` or ``"... is below 4.3 s at
    line 11 (decreasing)"``.
    """
    t = np.asarray(time, dtype=float)
    pat = np.asarray(patient)
    names = [f"row {i}" for i in range(len(t))] if labels is None else list(labels)
    out: list[str] = []
    last: dict = {}
    for i in range(len(t)):
        key = pat[i].item()
        j = last.get(key)
        if j is not None and not t[i] > t[j]:
            what = (f"duplicates {names[j]}" if t[i] == t[j]
                    else f"is below {t[j]:.6g} s at {names[j]} (decreasing)")
            out.append(f"{names[i]}: patient {key} time {t[i]:.6g} s {what}")
        if j is None or t[i] > t[j]:
            last[key] = i  # compare with the latest time seen, so one bad row is one report
    return out


def _check_time_order(cloud: PoseCloud, source: str, labels, strict: bool) -> PoseCloud:
    issues = time_order_issues(cloud.time, cloud.patient, labels=labels)
    if not issues:
        return cloud
    msg = _summarise(source, issues, len(cloud),
                     what="rows with a duplicated or decreasing time within their patient")
    if strict:
        raise CloudFormatError(msg + "\n(strict: refused; without strict the rows are kept "
                               "and reported)")
    warnings.warn(msg, CloudTimeWarning, stacklevel=3)
    return replace(cloud, time_issues=tuple(issues))


def _summarise(source: str, errors: list[str], n: int, what: str = "bad entries") -> str:
    shown = "\n  ".join(errors[:_MAX_REPORTED])
    more = f"\n  ... and {len(errors) - _MAX_REPORTED} more" if len(errors) > _MAX_REPORTED else ""
    return f"{source}: {len(errors)} {what} among {n} rows:\n  {shown}{more}"


def load_cloud(path: str | Path, *, strict: bool = False) -> PoseCloud:
    """Load a tracker export (``.csv`` or ``.npz``, see the module docstring).

    Rows with a duplicated or decreasing time within a patient are reported by row: a
    :class:`CloudTimeWarning` and ``PoseCloud.time_issues``; with ``strict`` a
    :class:`CloudFormatError` instead."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pose cloud file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        cloud, labels = _load_csv(path)
    elif suffix == ".npz":
        cloud, labels = _load_npz(path), None
    else:
        raise CloudFormatError(f"{path}: unknown cloud format {suffix!r}; use .csv or .npz")
    return _check_time_order(cloud, str(path), labels, strict)


def _load_csv(path: Path) -> tuple[PoseCloud, list[str]]:
    synthetic = False
    description = ""
    with path.open(newline="") as fh:
        lines = []
        for lineno, line in enumerate(fh, start=1):
            stripped = line.strip()
            if stripped.startswith("#"):
                body = stripped.lstrip("#").strip()
                if body.lower().startswith("synthetic"):
                    synthetic = True
                    description = body[len("synthetic"):].lstrip(": ").strip()
                continue
            if stripped:
                lines.append((lineno, line))
    if not lines:
        raise CloudFormatError(f"{path}: no header line and no data")
    header = [h.strip().lower() for h in next(csv.reader([lines[0][1]]))]
    cols: dict[str, int] = {}
    for canon, names in _ALIASES.items():
        for n in names:
            if n in header:
                cols[canon] = header.index(n)
                break
    missing = [c for c in _ALIASES if c not in cols]
    if missing:
        raise CloudFormatError(
            f"{path}: missing column(s) {', '.join(missing)}; header is {header}; "
            f"required: {', '.join(_ALIASES)} (patient optional)"
        )
    pcol = header.index("patient") if "patient" in header else None
    rows = lines[1:]
    if not rows:
        raise CloudFormatError(f"{path}: header only, no poses")
    n = len(rows)
    data = np.full((n, 8), np.nan)
    patient = np.zeros(n)
    errors: list[str] = []
    order = list(_ALIASES)
    for k, (lineno, line) in enumerate(rows):
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            errors.append(f"line {lineno}: {len(cells)} fields, header has {len(header)}")
            continue
        for j, canon in enumerate(order):
            cell = cells[cols[canon]].strip()
            try:
                data[k, j] = float(cell)
            except ValueError:
                errors.append(f"line {lineno}: {header[cols[canon]]} = {cell!r} is not a number")
        if pcol is not None:
            cell = cells[pcol].strip()
            try:
                val = float(cell)
                if not math.isfinite(val) or val != round(val):
                    raise ValueError
                patient[k] = val
            except ValueError:
                errors.append(f"line {lineno}: patient = {cell!r} is not an integer")
    if not errors:
        errors = _row_errors(data[:, 0], data[:, 1:4], data[:, 4:8], patient,
                             first_row=0, label="line")
        # _row_errors numbers rows from 0: map back to file lines.
        errors = [_relabel(e, rows) for e in errors]
    if errors:
        raise CloudFormatError(_summarise(str(path), errors, n))
    return (PoseCloud(data[:, 0], data[:, 1:4] * _MM, data[:, 4:8], patient.astype(np.int64),
                      synthetic, description), [f"line {lineno}" for lineno, _ in rows])


def _relabel(error: str, rows) -> str:
    head, rest = error.split(":", 1)
    idx = int(head.split()[1])
    return f"line {rows[idx][0]}:{rest}"


def _load_npz(path: Path) -> PoseCloud:
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise CloudFormatError(f"{path}: not a readable .npz file: {exc}") from None
    with z:
        missing = [k for k in ("time", "position_mm", "quaternion") if k not in z.files]
        if missing:
            raise CloudFormatError(
                f"{path}: missing array(s) {', '.join(missing)}; has {z.files}; required: "
                "time (N,), position_mm (N, 3), quaternion (N, 4); optional patient (N,)"
            )
        t = np.asarray(z["time"], dtype=float)
        p = np.asarray(z["position_mm"], dtype=float)
        q = np.asarray(z["quaternion"], dtype=float)
        n = len(t)
        pat = np.asarray(z["patient"]) if "patient" in z.files else np.zeros(n, dtype=np.int64)
        synthetic = bool(z["synthetic"]) if "synthetic" in z.files else False
        description = str(z["description"]) if "description" in z.files else ""
    if t.ndim != 1 or p.shape != (n, 3) or q.shape != (n, 4) or pat.shape != (n,):
        raise CloudFormatError(
            f"{path}: array shapes must be time (N,), position_mm (N, 3), quaternion (N, 4), "
            f"patient (N,); got {t.shape}, {p.shape}, {q.shape}, {pat.shape}"
        )
    if n == 0:
        raise CloudFormatError(f"{path}: no poses")
    errors = _row_errors(t, p, q, pat, first_row=0, label="row")
    if errors:
        raise CloudFormatError(_summarise(str(path), errors, n))
    return PoseCloud(t, p * _MM, q, pat, synthetic, description)


def save_cloud(cloud: PoseCloud, path: str | Path) -> Path:
    """Write a cloud as ``.csv`` or ``.npz`` (millimetres), readable by :func:`load_cloud`."""
    path = Path(path)
    suffix = path.suffix.lower()
    p_mm = cloud.position / _MM
    if suffix == ".npz":
        np.savez_compressed(path, time=cloud.time, position_mm=p_mm, quaternion=cloud.quaternion,
                            patient=cloud.patient, synthetic=np.bool_(cloud.synthetic),
                            description=np.str_(cloud.description))
    elif suffix == ".csv":
        with path.open("w", newline="") as fh:
            if cloud.synthetic:
                fh.write(f"# synthetic: {cloud.description or 'generated, not tracked data'}\n")
            w = csv.writer(fh)
            w.writerow(["time", "x_mm", "y_mm", "z_mm", "eta", "eps_x", "eps_y", "eps_z",
                        "patient"])
            for t, p, q, pat in zip(cloud.time, p_mm, cloud.quaternion, cloud.patient,
                                    strict=True):
                w.writerow([repr(float(t)), *(repr(float(v)) for v in p),
                            *(repr(float(v)) for v in q), int(pat)])
    else:
        raise CloudFormatError(f"{path}: unknown cloud format {suffix!r}; use .csv or .npz")
    return path
