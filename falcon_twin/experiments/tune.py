"""Tune the gains of the Fig 18 force controller through ``FalconTwin/GainTuning-v0`` and check
them on a held-out trajectory.

The optimiser is SciPy's bounded Nelder-Mead simplex (``scipy.optimize.minimize``,
``method="Nelder-Mead"`` with ``bounds``), started at the hand-tuned defaults, because:

* the cost is a simulation with quantised encoders, saturation and a safety layer: it has no
  gradient and finite differences of it are noise, so a derivative-free method is needed;
* there are three gains in a box, in log-scaled coordinates where a step is a ratio of the
  gain: a small, bounded problem, which is what a simplex handles well;
* each evaluation costs seconds of simulation, so a local search from a sensible start (the
  hand-tuned gains) spends the budget better than population methods
  (``differential_evolution`` needs tens of evaluations per generation) or surrogate
  optimisers (optuna's TPE, which would add a dependency for no gain at this size).

The cost is made deterministic by common random numbers: every evaluation resets the env with
the same seed, so all gains are compared on the same segments. The best gains seen are kept
(Nelder-Mead's last simplex may hold a worse point). The segments of an evaluation are
independent given the seed, so they can run as tasks on a :func:`process_pool` or a Dask
cluster (:func:`tune`'s ``workers`` and ``executor``) with the results of the serial run.

The held-out trajectories are a point-to-point sequence between biopsy targets and a random
smooth path drawn with a seed the tuning never uses (:func:`heldout_rmse`). The thesis's Fig 19
ellipse (6.2, after the ellipse experiment's 2 s lead-in) is reported too
(:func:`ellipse_rmse`): it is slow (20 mm/s), and the hand-tuned gains already follow it to a
few tenths of a millimetre, close to the error the encoder quantisation alone leaves.

:func:`run_experiment` is ``falcon-twin tune``: every robot tuned (side by side on one pool of
``workers`` processes, or on a Dask cluster given by ``scheduler``), one gains file per robot
(``gains_<robot>.toml``, loaded by :func:`falcon_twin.envs.gains.load_gains`), ``metrics.json``
and ``index.html``; its results are those of ``workers=1`` (the reference run in this process).
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing
import multiprocessing.forkserver
import os
import pickle
import threading
import time
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np
from scipy import optimize
from tqdm import tqdm

import falcon_twin.envs  # noqa: F401  (registers the ids)
from falcon_twin import workspace
from falcon_twin.control import PlatformEstimator
from falcon_twin.control.gains import FORCE_LIMIT
from falcon_twin.control.trajectory import thesis_ellipse, with_lead_in
from falcon_twin.envs import gains as gain_box
from falcon_twin.envs.base import make_sim
from falcon_twin.envs.gain_tuning_v0 import run_segment
from falcon_twin.envs.references import make_reference
from falcon_twin.experiments.parallel import default_workers
from falcon_twin.experiments.results import results_dir, write_index, write_json
from falcon_twin.params import FalconParams

__all__ = ["TuneResult", "tune", "process_pool", "warm_up", "heldout_rmse", "ellipse_rmse",
           "tune_robot", "run_experiment", "format_report", "ENV_ID"]

ENV_ID = "FalconTwin/GainTuning-v0"
HELDOUT_LEAD_IN = 2.0  # s, the ellipse experiment's LEAD_IN
#: seed of the held-out trajectories (the tuning's segments come from the env's own seeding)
HELDOUT_SEED = 20_170_601


@dataclass
class TuneResult:
    """What :func:`tune` found: gains (SI), costs (mm, minus the env's reward per segment)."""

    robot: str
    gains: dict
    cost: float
    default_gains: dict
    default_cost: float
    evaluations: int
    history: list = field(default_factory=list)  # (gains, cost) per evaluation
    status: str = ""


def tune(
    params: FalconParams,
    *,
    segments: int = 3,
    segment_duration: float = 2.0,
    seed: int = 0,
    maxfev: int = 40,
    progress: bool = True,
    progress_position: int = 0,
    env_kwargs: dict | None = None,
    workers: int = 1,
    executor: Executor | None = None,
) -> TuneResult:
    """Minimise the mean cost of ``segments`` segments of GainTuning-v0 over the gains with
    bounded Nelder-Mead from the hand-tuned defaults, at most ``maxfev`` evaluations (each
    runs ``segments`` segments of ``segment_duration`` s). ``progress_position`` is the row of
    the tqdm bar (robots tuned side by side).

    ``workers = 1`` (and no ``executor``) runs every evaluation here, through the env's
    ``reset(seed)`` and ``step``: the reference run. Otherwise each evaluation's segments are
    tasks (:meth:`GainTuningEnv.segment_references` and
    :meth:`~GainTuningEnv.evaluate_segment` on a copy of the env in the worker) on
    ``executor`` (any :class:`concurrent.futures.Executor`, e.g. ``distributed.Client(address)
    .get_executor()``), else on a :func:`process_pool` of ``workers`` processes made for this
    call; the vertices of the initial simplex are submitted together. Nelder-Mead asks for
    the same points in the same order and each segment's reward is computed by the same code
    on the same inputs, so the gains, costs and history are those of the reference run."""
    if not (isinstance(maxfev, int) and maxfev >= 2):
        raise ValueError(f"maxfev must be an integer >= 2, got {maxfev!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    spec = {"params": params, "segments": segments, "segment_duration": segment_duration,
            **(env_kwargs or {})}
    env = gym.make(ENV_ID, **spec)  # also checks the arguments here, before any task
    own_pool = executor is None and workers > 1
    if own_pool:
        executor = process_pool(workers)
    spec_key = hashlib.sha256(pickle.dumps(spec)).hexdigest() if executor is not None else ""
    cache: dict[tuple, float] = {}
    pending: dict[tuple, list] = {}  # submitted, not yet asked for
    history: list = []
    bar = None
    if progress:
        bar = tqdm(total=maxfev, desc=f"tune {params.name}", unit="eval",
                   position=progress_position)

    def key_of(a: np.ndarray) -> tuple:
        return tuple(np.round(a, 12))

    def submit(a: np.ndarray) -> None:
        key = key_of(a)
        if executor is not None and key not in cache and key not in pending:
            pending[key] = [executor.submit(_segment_reward, spec_key, spec, seed, k,
                                            a.astype(np.float32)) for k in range(segments)]

    def cost(a: np.ndarray) -> float:
        a = np.clip(np.asarray(a, dtype=float), -1.0, 1.0)
        key = key_of(a)
        if key in cache:
            return cache[key]
        total = 0.0
        if executor is None:  # the reference run
            env.reset(seed=seed)
            for _ in range(segments):
                _, reward, _, _, _ = env.step(a.astype(np.float32))
                total -= reward
        else:
            submit(a)
            for fut in pending.pop(key):  # in segment order, as the reference run adds them
                total -= fut.result()
        c = total / segments
        cache[key] = c
        history.append((gain_box.from_action(a.astype(np.float32)), c))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(best=f"{min(cache.values()):.2f} mm")
        return c

    try:
        x0 = gain_box.to_action(gain_box.hand_tuned())
        simplex = np.clip(np.vstack([x0] + [x0 + 0.3 * e for e in np.eye(len(x0))]), -1, 1)
        for vertex in simplex[:maxfev - 1]:  # the vertices Nelder-Mead will ask for first
            submit(vertex)
        c0 = cost(x0)
        res = optimize.minimize(
            cost, x0, method="Nelder-Mead", bounds=[(-1.0, 1.0)] * len(x0),
            options={"maxfev": maxfev - 1, "initial_simplex": simplex,
                     "xatol": 1e-3, "fatol": 1e-2},
        )
    finally:
        for futures in pending.values():  # submitted ahead and never asked for
            for fut in futures:
                fut.cancel()
        if bar is not None:
            bar.close()
        env.close()
        if own_pool:
            executor.shutdown(cancel_futures=True)
    best_gains, best_cost = min(history, key=lambda h: h[1])
    return TuneResult(params.name, best_gains, float(best_cost),
                      gain_box.from_action(x0.astype(np.float32)), float(c0), len(history),
                      history, str(res.message))


#: thread counts of the pool's processes: one process per core, one thread per process
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "NUMBA_NUM_THREADS": "1"}


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` processes (default
    :func:`default_workers`) for :func:`tune`, each with one BLAS, OpenMP and numba thread.

    The processes fork from multiprocessing's ``forkserver``, which imports the env and
    compiles its kernels once (:func:`warm_up`); it is started here with the one-thread
    settings in its environment (a forkserver this process had already started keeps its own;
    numba is still set to one thread in each worker)."""
    workers = default_workers() if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    try:
        ctx = multiprocessing.get_context("forkserver")
    except ValueError:  # pragma: no cover - no forkserver (Windows): plain spawned workers
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    ctx.set_forkserver_preload(["falcon_twin.experiments._forkserver_warmup"])  # calls warm_up()
    saved = {k: os.environ.get(k) for k in _ONE_THREAD}
    os.environ.update(_ONE_THREAD)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return ProcessPoolExecutor(workers, mp_context=ctx)


def warm_up() -> None:
    """Run one 10 ms GainTuning-v0 segment, so that its compiled kernels are ready in this
    process (the forkserver's, before it forks the pool's workers). A failure is left to the
    workers' first task to report."""
    try:
        env = gym.make(ENV_ID, segments=1, segment_duration=0.01).unwrapped
        try:
            ((family, traj),) = env.segment_references(0)
            env.evaluate_segment(gain_box.to_action(gain_box.hand_tuned()), family, traj)
        finally:
            env.close()
    except Exception:  # noqa: BLE001  (only a head start: the tasks report real errors)
        pass


_WORKER = threading.local()  # per worker thread: {spec key: (env, {seed: references})}
_WORKER_ENVS_KEPT = 4


def _segment_reward(spec_key: str, spec: dict, seed: int, k: int, action: np.ndarray) -> float:
    """Reward of segment ``k`` of the episode reset with ``seed``, on this worker's copy of the
    env ``spec`` (built on first use and kept)."""
    envs = getattr(_WORKER, "envs", None)
    if envs is None:
        envs = _WORKER.envs = {}
        try:
            numba.set_num_threads(1)
        except ValueError:  # pragma: no cover - a numba without threading layer
            pass
    if spec_key not in envs:
        while len(envs) >= _WORKER_ENVS_KEPT:  # oldest first
            envs.pop(next(iter(envs)))[0].close()
        envs[spec_key] = (gym.make(ENV_ID, **spec).unwrapped, {})
    env, refs = envs[spec_key]
    if seed not in refs:
        refs[seed] = env.segment_references(seed)
    family, traj = refs[seed][k]
    _, reward, _ = env.evaluate_segment(action, family, traj)
    return reward


def _run(params, traj, gains, duration, skip, control_period, force_limit, encoder,
         backend_kwargs) -> dict:
    backend = make_sim(params, control_period, **{"encoder": encoder, **(backend_kwargs or {})})
    try:
        backend.home()
        return run_segment(
            backend, params, traj, gains, duration=duration, skip=skip,
            force_limit=FORCE_LIMIT if force_limit is None else force_limit,
        )
    finally:
        backend.close()


def heldout_rmse(
    params: FalconParams,
    gains: dict,
    *,
    seed: int = HELDOUT_SEED,
    duration: float = 4.0,
    families: tuple[str, ...] = ("point_to_point", "random"),
    control_period: float = 1e-3,
    force_limit: float | None = None,
    encoder: str = "quadrature",
    backend_kwargs: dict | None = None,
) -> dict:
    """Figures of ``gains`` on the held-out trajectories: one reference of ``duration`` s per
    family, drawn from ``numpy.random.default_rng(seed)`` (a seed the tuning does not use), from
    the robot's home. ``rmse_norm_mm`` is the RMS over all of them; ``unstable`` if any was;
    ``per_family`` holds each one's figures. ``encoder`` as in GainTuning-v0."""
    backend = make_sim(params, control_period, **{"encoder": encoder, **(backend_kwargs or {})})
    try:  # the robot's start, as the controller measures it
        start = PlatformEstimator(params).update(backend.home().theta1)
    finally:
        backend.close()
    rng = np.random.default_rng(seed)
    per = {}
    for family in families:
        traj = make_reference(family, params, rng, duration, start=start)
        per[family] = _run(params, traj, gains, duration, 0.0, control_period, force_limit,
                           encoder, backend_kwargs)
    rms = float(np.sqrt(np.mean([f["rmse_norm_mm"] ** 2 for f in per.values()])))
    return {"rmse_norm_mm": rms, "unstable": any(f["unstable"] for f in per.values()),
            "reason": "; ".join(f"{k}: {f['reason']}" for k, f in per.items() if f["reason"]),
            "per_family": per}


def ellipse_rmse(
    params: FalconParams,
    gains: dict,
    *,
    duration: float = 2 * math.pi / 0.5,
    control_period: float = 1e-3,
    force_limit: float | None = None,
    encoder: str = "quadrature",
    backend_kwargs: dict | None = None,
) -> dict:
    """Figures of ``gains`` on the Fig 19 ellipse (thesis 6.2) for ``duration`` s (default one
    turn, 12.6 s) after the ellipse experiment's 2 s minimum-jerk lead-in from home, which is
    left out of the figures."""
    ellipse = thesis_ellipse(params, periods=duration * 0.5 / (2 * math.pi))
    traj = with_lead_in(ellipse, workspace.home_position(params), HELDOUT_LEAD_IN)
    return _run(params, traj, gains, HELDOUT_LEAD_IN + duration, HELDOUT_LEAD_IN,
                control_period, force_limit, encoder, backend_kwargs)


def tune_robot(
    robot: str | Path | FalconParams,
    out: str | Path,
    *,
    heldout_duration: float = 4.0,
    ellipse_duration: float | None = 2 * math.pi / 0.5,
    **tune_kwargs,
) -> dict:
    """Tune one robot (a preset name, a parameter file or a FalconParams), write
    ``<out>/gains_<robot>.toml`` (:func:`falcon_twin.envs.gains.save_gains`) and return the
    figures: tuning costs, the tuning's wall time and evaluations per second, the held-out
    RMSE of the defaults and of the tuned gains, and (unless ``ellipse_duration`` is None)
    their RMSE on the Fig 19 ellipse. ``tune_kwargs`` go to :func:`tune` (``workers``,
    ``executor``: where the evaluations run); with an ``executor`` the held-out and ellipse
    runs are tasks on it too."""
    if isinstance(robot, FalconParams):
        params = robot
    else:
        params = FalconParams.resolve(robot)
    t0 = time.perf_counter()
    res = tune(params, **tune_kwargs)
    seconds = time.perf_counter() - t0
    checks = {"before": (heldout_rmse, res.default_gains, heldout_duration),
              "after": (heldout_rmse, res.gains, heldout_duration)}
    if ellipse_duration is not None:
        checks.update(ellipse_default=(ellipse_rmse, res.default_gains, ellipse_duration),
                      ellipse_tuned=(ellipse_rmse, res.gains, ellipse_duration))
    executor = tune_kwargs.get("executor")
    if executor is None:
        done = {k: f(params, g, duration=d) for k, (f, g, d) in checks.items()}
    else:  # side by side on the tuning's executor: the same functions on the same inputs
        futures = {k: executor.submit(f, params, g, duration=d) for k, (f, g, d) in checks.items()}
        done = {k: fut.result() for k, fut in futures.items()}
    before, after = done.pop("before"), done.pop("after")
    cut = 100.0 * (1.0 - after["rmse_norm_mm"] / before["rmse_norm_mm"])
    ellipse = done  # ellipse_default, ellipse_tuned (or nothing)
    out = Path(out)
    path = gain_box.save_gains(
        out / f"gains_{params.name}.toml", res.gains, robot=params.name,
        tuning={
            "optimiser": "scipy.optimize.minimize Nelder-Mead (bounded)",
            "evaluations": res.evaluations,
            "training_cost_mm": round(res.cost, 4),
            "default_training_cost_mm": round(res.default_cost, 4),
            "heldout": "point-to-point and random smooth references, held-out seed",
            "heldout_duration_s": float(heldout_duration),
            "heldout_rmse_mm": round(after["rmse_norm_mm"], 4),
            "default_heldout_rmse_mm": round(before["rmse_norm_mm"], 4),
            "heldout_rmse_cut_percent": round(cut, 2),
        },
    )
    return {
        "robot": params.name, "gains": res.gains, "default_gains": res.default_gains,
        "units": dict(gain_box.UNITS), "training_cost_mm": res.cost,
        "default_training_cost_mm": res.default_cost, "evaluations": res.evaluations,
        "tune_seconds": seconds, "evaluations_per_second": res.evaluations / seconds,
        "optimiser_status": res.status, "heldout_default": before, "heldout_tuned": after,
        "heldout_rmse_cut_percent": cut, "gains_file": str(path), **ellipse,
    }


def run_experiment(
    robots=("original", "optimized"),
    out: str | Path | None = None,
    *,
    maxfev: int = 40,
    segments: int = 3,
    segment_duration: float = 2.0,
    heldout_duration: float = 4.0,
    ellipse_duration: float | None = 2 * math.pi / 0.5,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> dict:
    """Tune every robot of ``robots`` (presets, parameter files or FalconParams) with
    :func:`tune_robot`; write their gains files, ``metrics.json`` and ``index.html`` to ``out``
    (default ``results/tune``) and return the metrics (with ``folder``): ``robots`` (one
    :func:`tune_robot` record each), ``status`` (``"failed"`` when a robot's tuned gains are
    unstable on a held-out reference, listed in ``unstable``), ``workers``, ``address`` (the
    scheduler's) and ``wall_seconds``. The evaluations' segments run on a :func:`process_pool`
    of ``workers`` processes (default one per core; 1: in this process) or, with ``scheduler``
    (``tcp://HOST:PORT``), on that Dask
    cluster; the robots are tuned side by side on it. ``settings`` records the arguments that
    decide the figures (the run is seeded: the same settings give the same figures)."""
    robots = list(robots)
    folder = results_dir(out, "tune")
    workers = default_workers() if workers is None else workers
    client = executor = None
    if scheduler:
        from falcon_twin.optimize.distributed import connect  # deferred: dask

        client = connect(scheduler)
        executor = client.get_executor(pure=False)
    elif workers > 1:
        executor = process_pool(workers)

    def one(i_robot):
        i, robot = i_robot
        return tune_robot(robot, folder, heldout_duration=heldout_duration,
                          ellipse_duration=ellipse_duration, maxfev=maxfev,
                          segments=segments, segment_duration=segment_duration, seed=seed,
                          progress=progress, progress_position=i, executor=executor)

    t0 = time.perf_counter()
    try:
        if executor is None:
            results = [one(ir) for ir in enumerate(robots)]
        else:  # the robots side by side: their segments fill the workers together
            with ThreadPoolExecutor(len(robots)) as threads:
                results = list(threads.map(one, enumerate(robots)))
    finally:
        if client is not None:
            client.close()
        elif executor is not None:
            executor.shutdown(cancel_futures=True)
    wall = time.perf_counter() - t0
    unstable = [r["robot"] for r in results if r["heldout_tuned"]["unstable"]]
    settings = {"maxfev": maxfev, "segments": segments, "segment_duration": segment_duration,
                "heldout_duration": heldout_duration, "ellipse_duration": ellipse_duration,
                "seed": seed}
    metrics = {"robots": results, "status": "failed" if unstable else "ok",
               "settings": settings, "workers": None if scheduler else workers,
               "address": scheduler, "wall_seconds": wall}
    write_json(folder / "metrics.json", metrics)
    write_index(folder, title="tune: PID gains tuned on the gym env, checked on held-out "
                              "references", metrics=metrics, tables={"robots": results})
    return {**metrics, "unstable": unstable, "folder": str(folder)}


def _robot_report(r: dict) -> str:
    g, d = r["gains"], r["default_gains"]
    before, after = r["heldout_default"], r["heldout_tuned"]
    return "\n".join([
        f"{r['robot']}: {r['evaluations']} evaluations in {r['tune_seconds']:.1f} s "
        f"({r['evaluations_per_second']:.3f} evaluations/s; {r['optimiser_status']})",
        f"  hand-tuned kp {d['kp']:.1f} N/m, ki {d['ki']:.1f} N/(m s), kd {d['kd']:.2f} N s/m",
        f"  tuned      kp {g['kp']:.1f} N/m, ki {g['ki']:.1f} N/(m s), kd {g['kd']:.2f} N s/m",
        f"  training cost {r['default_training_cost_mm']:.3f} -> {r['training_cost_mm']:.3f} mm",
        f"  held-out RMSE (biopsy point-to-point, random path) {before['rmse_norm_mm']:.3f} "
        f"-> {after['rmse_norm_mm']:.3f} mm ({r['heldout_rmse_cut_percent']:.0f} % less)"
        + ("  UNSTABLE" if after["unstable"] else ""),
        *([f"  Fig 19 ellipse RMSE {r['ellipse_default']['rmse_norm_mm']:.3f} -> "
           f"{r['ellipse_tuned']['rmse_norm_mm']:.3f} mm"] if "ellipse_tuned" in r else []),
        f"  gains file {r['gains_file']}",
    ])


def format_report(metrics: dict) -> str:
    """The report of :func:`run_experiment`: per robot the gains, costs and held-out RMSE
    before and after, the tuning's evaluations per second and where they ran, the folder, and
    FAILED with the unstable robots."""
    results = metrics["robots"]
    if metrics["address"]:
        where = f"the Dask cluster at {metrics['address']}"
    elif metrics["workers"] > 1:
        where = f"{metrics['workers']} worker processes"
    else:
        where = "this process"
    evaluations = sum(r["evaluations"] for r in results)
    lines = [_robot_report(r) for r in results]
    lines.append(f"tuning: {evaluations} evaluations in {metrics['wall_seconds']:.1f} s with the "
                 f"held-out checks ({where}); tuning alone "
                 + ", ".join(f"{r['robot']} {r['evaluations_per_second']:.3f}" for r in results)
                 + " evaluations/s")
    if "folder" in metrics:
        lines.append(f"gains files and metrics.json in {metrics['folder']}/")
    unstable = [r["robot"] for r in results if r["heldout_tuned"]["unstable"]]
    if unstable:  # a tuned controller that e-stops or runs off on a held-out reference
        lines.append(f"FAILED: the tuned gains of {', '.join(unstable)} are unstable on a "
                     "held-out reference")
    return "\n".join(lines)
