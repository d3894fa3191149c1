"""Algorithm 1 (thesis section 4.3): the discrete search over ``[a, b, d, r, pv0, z]``.

:func:`grid_search` evaluates every parameter set of a :class:`~falcon_twin.optimize.grid.Grid`
on a cloud with the fast kernel, in chunks of designs (a progress bar, optionally on a Dask
cluster), and keeps the whole result arrays, so both selection rules can be applied:

* faithful (Algorithm 1 lines 16-19): the greatest mean manipulability (eq 44) over the
  reached points, ties to the first set in loop order (line 17 is a strict ``>``); a point is
  reached when the inverse model exists for every leg (the thesis states no joint ranges);
* well-posed (ERRATA, "the cost itself is ill-posed"): among the sets whose *good* points
  (reached, in the design's working assembly mode, ``|det A_r| >= det_margin``) cover at least
  ``coverage`` of the cloud, the greatest mean ``1/cond(J)`` over the good points (a
  scale-free dexterity in (0, 1]); points count only inside the joint ranges.

``joint_limits`` overrides the mode's rule for the joint ranges (False in faithful mode, True
in well-posed mode).

When a grid varies ``a, b, d, r, pv0``, every other field of the parameters (``c``, ``s``,
``phi``, the joint ranges, and also the masses and drive constants of a saved winner) keeps
the value of the base parameter set.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon_twin.data.frames import DesignCloud
from falcon_twin.optimize.grid import PARAM_NAMES, Grid, resolve_grid
from falcon_twin.optimize.kernel import GridOutput, evaluate_designs
from falcon_twin.params import FalconParams

__all__ = ["SearchResult", "grid_search", "refine_grid", "algorithm1", "MODES",
           "DEFAULT_COVERAGE", "DEFAULT_DET_MARGIN"]

MODES = ("faithful", "wellposed")
#: well-posed mode: minimum fraction of the cloud that must be good points
DEFAULT_COVERAGE = 0.99
#: well-posed mode: singularity margin on |det A_r| (rows of A_r are unit vectors)
DEFAULT_DET_MARGIN = 0.05
_MM = 1e-3


@dataclass
class SearchResult:
    """A grid evaluated on a cloud. Arrays have the grid's shape ``(na, nb, nd, nr, npv, nz)``.

    ``reached``/``mean_w``: faithful quantities; ``good``/``mean_inv_cond``/``mean_w_good``/
    ``min_abs_det``: well-posed ones (None in faithful mode). ``mean_*`` are NaN where no
    point counts; ``mean_inv_cond`` is also NaN where it was skipped (coverage not met).
    ``joint_limits``: whether points counted only inside the joint ranges of ``base``.
    ``cloud``: the :class:`~falcon_twin.data.DesignCloud` searched on (positions with their
    probe orientations), when the search was given one; not saved to files.
    """

    grid: Grid
    base: FalconParams
    n_points: int
    mode: str
    reached: np.ndarray
    mean_w: np.ndarray
    good: np.ndarray | None = None
    mean_w_good: np.ndarray | None = None
    mean_inv_cond: np.ndarray | None = None
    min_abs_det: np.ndarray | None = None
    coverage: float = DEFAULT_COVERAGE
    det_margin: float = DEFAULT_DET_MARGIN
    cloud_label: str = ""
    extra: dict = field(default_factory=dict)
    joint_limits: bool = False
    cloud: DesignCloud | None = field(default=None, repr=False)

    # -- selection ------------------------------------------------------------------------
    def best_index(self, mode: str | None = None) -> int:
        """Flat index (Algorithm 1 order) of the winner under ``mode`` (default: own mode)."""
        mode = self.mode if mode is None else mode
        if mode == "faithful":
            score = np.where(self.reached > 0, self.mean_w, -np.inf).ravel()
            if not np.any(np.isfinite(score)):
                raise RuntimeError(f"no parameter set of {self.grid.name!r} reaches any point")
            return int(np.argmax(score))  # first maximum: the strict ">" of line 17
        if mode == "wellposed":
            if self.good is None:
                raise ValueError("this search ran in faithful mode: no well-posed quantities")
            feasible = self.good >= self.min_good
            score = np.where(feasible & np.isfinite(self.mean_inv_cond), self.mean_inv_cond,
                             -np.inf).ravel()
            if not np.any(np.isfinite(score)):
                raise RuntimeError(
                    f"no parameter set of {self.grid.name!r} has good points on "
                    f"{self.coverage:.1%} of the cloud (best: {self.good.max()} of "
                    f"{self.n_points}); lower the coverage or the det margin"
                )
            return int(np.argmax(score))
        raise ValueError(f"unknown mode {mode!r}; valid modes: {', '.join(MODES)}")

    @property
    def min_good(self) -> int:
        return int(math.ceil(self.coverage * self.n_points - 1e-9))

    def point(self, k: int | None = None) -> dict[str, float]:
        """Parameter values (metres) of flat index ``k`` (default: the winner)."""
        return self.grid.point(self.best_index() if k is None else k)

    def params(self, k: int | None = None, name: str | None = None) -> FalconParams:
        """The base parameters with the lengths of set ``k`` (default: the winner)."""
        p = self.point(k)
        return self.base.replace(a=p["a"], b=p["b"], d=p["d"], r=p["r"], pv0=p["pv0"],
                                 name=name or f"{self.mode}-{self.grid.name}")

    def summary(self, k: int | None = None) -> dict:
        """Numbers of set ``k`` (default: the winner), millimetres for lengths."""
        k = self.best_index() if k is None else int(k)
        idx = np.unravel_index(k, self.grid.shape)
        out = {n + "_mm": round(v / _MM, 6) for n, v in self.grid.point(k).items()}
        out["reached"] = int(self.reached[idx])
        out["reached_fraction"] = float(self.reached[idx] / self.n_points)
        out["mean_w"] = float(self.mean_w[idx])
        if self.good is not None:
            out["good"] = int(self.good[idx])
            out["good_fraction"] = float(self.good[idx] / self.n_points)
            out["mean_inv_cond"] = float(self.mean_inv_cond[idx])
            out["min_abs_det_Ar"] = float(self.min_abs_det[idx])
        return out

    # -- files ----------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the result arrays and metadata to ``.npz``."""
        path = Path(path)
        arrays = {n: getattr(self, n) for n in ("reached", "mean_w", "good", "mean_w_good",
                                                "mean_inv_cond", "min_abs_det")
                  if getattr(self, n) is not None}
        arrays.update({f"grid_{n}": getattr(self.grid, n) for n in PARAM_NAMES})
        meta = {"grid": self.grid.name, "mode": self.mode, "n_points": self.n_points,
                "coverage": self.coverage, "det_margin": self.det_margin,
                "cloud": self.cloud_label, "base": self.base.to_toml(), "extra": self.extra,
                "joint_limits": self.joint_limits}
        np.savez_compressed(path, meta=np.str_(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> SearchResult:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            grid = Grid(**{n: z[f"grid_{n}"] for n in PARAM_NAMES}, name=meta["grid"])
            arrays = {n: (z[n] if n in z.files else None) for n in
                      ("reached", "mean_w", "good", "mean_w_good", "mean_inv_cond",
                       "min_abs_det")}
        return cls(grid, FalconParams.from_toml(meta["base"]), meta["n_points"], meta["mode"],
                   coverage=meta["coverage"], det_margin=meta["det_margin"],
                   cloud_label=meta["cloud"], extra=meta["extra"],
                   joint_limits=bool(meta.get("joint_limits", True)), **arrays)


def _designs(grid: Grid) -> np.ndarray:
    # Evaluation order: a innermost, so that a chunk holds designs that share b, d, r, pv0
    # (the kernel reuses their leg data); results are put back in Algorithm 1's order.
    b, d, r, pv0, a = np.meshgrid(grid.b, grid.d, grid.r, grid.pv0, grid.a, indexing="ij")
    return np.stack([m.ravel() for m in (a, b, d, r, pv0)], axis=-1)


def _to_grid_order(arr: np.ndarray, grid: Grid) -> np.ndarray:
    na, nb, nd, nr, npv, nz = grid.shape
    return np.ascontiguousarray(arr.reshape(nb, nd, nr, npv, na, nz)
                                .transpose(4, 0, 1, 2, 3, 5))


def _evaluate_chunk(base, cloud_xyz, designs, z, wellposed, det_margin, cond_min_good,
                    joint_limits=True):
    # Top-level so that Dask can ship it to workers by reference.
    return evaluate_designs(base, cloud_xyz, designs, z, wellposed=wellposed,
                            det_margin=det_margin, cond_min_good=cond_min_good,
                            joint_limits=joint_limits)


def grid_search(
    base: FalconParams | str,
    grid: Grid | str | Path,
    cloud_xyz,
    *,
    mode: str = "faithful",
    coverage: float = DEFAULT_COVERAGE,
    det_margin: float = DEFAULT_DET_MARGIN,
    chunk: int = 512,
    progress: bool = False,
    client=None,
    cloud_label: str = "",
    joint_limits: bool | None = None,
) -> SearchResult:
    """Evaluate every set of ``grid`` on ``cloud_xyz`` ``(N, 3)`` (metres, base frame), or on
    a :class:`~falcon_twin.data.DesignCloud`, which the result keeps (``result.cloud``, with
    the probe orientations).

    Parameters
    ----------
    base : the parameter set whose other fields (c, s, phi, joint ranges) are kept.
    mode : ``"faithful"`` (Algorithm 1) or ``"wellposed"`` (also the well-posed quantities).
    coverage, det_margin : the well-posed constraint and singularity margin; ``1/cond(J)``
        is computed only where the coverage can be met.
    chunk : designs (``a, b, d, r, pv0`` combinations) per kernel call or Dask task.
    progress : show a tqdm progress bar over the chunks (on stderr).
    client : a ``dask.distributed.Client``; chunks become tasks on its cluster. Results are
        identical to a local run (each design's sums are computed the same way).
    joint_limits : count points only inside the joint ranges of ``base``; default None: off
        in faithful mode (Algorithm 1 as stated: the inverse model exists for every leg), on
        in well-posed mode.
    """
    base = FalconParams.resolve(base)
    grid = resolve_grid(grid)
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; valid modes: {', '.join(MODES)}")
    if not 0.0 < coverage <= 1.0:
        raise ValueError(f"coverage must be in (0, 1], got {coverage!r}")
    if not det_margin >= 0.0:
        raise ValueError(f"det_margin must be >= 0, got {det_margin!r}")
    if int(chunk) < 1:
        raise ValueError(f"chunk must be a positive number of designs, got {chunk!r}")
    design_input = cloud_xyz if isinstance(cloud_xyz, DesignCloud) else None
    if design_input is not None and not cloud_label:
        cloud_label = design_input.label
    cloud_xyz = np.ascontiguousarray(np.asarray(cloud_xyz, dtype=float))
    if cloud_xyz.ndim != 2 or cloud_xyz.shape[1] != 3 or len(cloud_xyz) == 0:
        raise ValueError(f"cloud_xyz must have shape (N, 3) with N >= 1, got {cloud_xyz.shape}")
    n_pts = len(cloud_xyz)
    wellposed = mode == "wellposed"
    joint_limits = wellposed if joint_limits is None else bool(joint_limits)
    min_good = int(math.ceil(coverage * n_pts - 1e-9))
    designs = _designs(grid)
    starts = list(range(0, len(designs), int(chunk)))
    pieces: list[GridOutput] = [None] * len(starts)  # type: ignore[list-item]
    bar = None
    if progress:
        bar = tqdm(total=grid.size, unit="set", unit_scale=True, desc=f"{grid.name} ({mode})")
    args = (grid.z, wellposed, det_margin, min_good, joint_limits)
    if client is None:
        for i, s in enumerate(starts):
            pieces[i] = _evaluate_chunk(base, cloud_xyz, designs[s:s + chunk], *args)
            if bar is not None:
                bar.update(len(designs[s:s + chunk]) * grid.z.size)
    else:
        from distributed import as_completed  # deferred: dask is the optional cluster extra

        cloud_f = client.scatter(cloud_xyz, broadcast=True)
        futures = {client.submit(_evaluate_chunk, base, cloud_f, designs[s:s + chunk], *args,
                                 pure=False): i for i, s in enumerate(starts)}
        for fut in as_completed(futures):
            i = futures[fut]
            pieces[i] = fut.result()
            if bar is not None:
                bar.update(len(designs[starts[i]:starts[i] + chunk]) * grid.z.size)
    if bar is not None:
        bar.close()
    out = GridOutput(*(_to_grid_order(np.concatenate([p[f] for p in pieces]), grid)
                       for f in range(len(GridOutput._fields))))
    shape = grid.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_w = np.where(out.reached > 0, out.sum_w / out.reached, np.nan)
        res = SearchResult(grid, base, n_pts, mode, out.reached.reshape(shape),
                           mean_w.reshape(shape), coverage=coverage, det_margin=det_margin,
                           cloud_label=cloud_label, joint_limits=joint_limits,
                           cloud=design_input)
        if wellposed:
            res.good = out.good.reshape(shape)
            res.mean_w_good = np.where(out.good > 0, out.sum_w_good / out.good,
                                       np.nan).reshape(shape)
            res.mean_inv_cond = np.where(out.good > 0, out.sum_inv_cond / out.good,
                                         np.nan).reshape(shape)
            res.min_abs_det = out.min_abs_det.reshape(shape)
    return res


def refine_grid(grid: Grid, point: dict[str, float], *, name: str | None = None) -> Grid:
    """The refinement step of section 4.4: around the winner, each parameter takes the
    winner and the winner +- half of its old step (steps halved; Table 3 around the Table 2
    winner is this rule, except its wider ``d`` range and its ``z`` step). The refined grid may
    leave the old one's range, so a winner on a bound (the thesis's ``z = 100`` mm on the lower
    bound of Tables 2 and 3, ERRATA E11) is tested beyond it. A parameter with one value keeps
    it; lengths stay positive."""
    vals = {}
    for n in PARAM_NAMES:
        v = getattr(grid, n)
        centre = point[n]
        if v.size < 2:
            vals[n] = np.array([centre])
            continue
        step = float(np.min(np.diff(v))) / 2.0
        cand = centre + step * np.array([-1.0, 0.0, 1.0])
        if n != "z":
            cand = cand[cand > 0]
        vals[n] = cand
    return Grid(**vals, name=name or f"{grid.name}-refined")


def algorithm1(base, cloud_xyz, grid="table2", *, refinements: int = 1, mode="faithful",
               **kwargs) -> list[SearchResult]:
    """Algorithm 1 with its refinement: the grid, then ``refinements`` refined grids around
    each previous winner (section 4.4). Returns every stage's result."""
    results = [grid_search(base, grid, cloud_xyz, mode=mode, **kwargs)]
    for i in range(refinements):
        prev = results[-1]
        g = refine_grid(prev.grid, prev.point(), name=f"{prev.grid.name}-r{i + 1}")
        results.append(grid_search(base, g, cloud_xyz, mode=mode, **kwargs))
    return results


