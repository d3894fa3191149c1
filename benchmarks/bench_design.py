"""Benchmark of the designer (falcon-twin design): designs evaluated per second.

Measured in one run on the default (SYNTHETIC) cloud, 10,954 poses plus 4,096 hazard samples per
design:

* the numpy models (falcon_twin.kinematics, dynamics, workspace) on a few designs: the plain
  reference;
* the numba kernel (falcon_twin.optimize.design.evaluate) on random designs, one thread and
  all threads, and its ratio to the reference;
* the whole NSGA-II run of ``--designs`` designs (default 20,000: the issue asks for under
  2 minutes here), locally, and with ``--dask N`` also on a local Dask cluster of N workers with
  one thread each (ratio to the local run).

Wall time depends on what else runs on the machine; the CPU time of this process is printed
beside it. Exit status 1 (FAILED) when the run takes longer than ``--goal`` seconds.

    .venv/bin/python benchmarks/bench_design.py [--designs 20000] [--dask 2] [--goal 120]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from benchrun import BenchRun, add_json_argument, goal

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize.design import Designer, load_space, run_nsga2
from falcon_twin.optimize.design.report import numpy_check
from falcon_twin.optimize.kernel import set_threads


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=20000)
    ap.add_argument("--pop", type=int, default=200)
    ap.add_argument("--dask", type=int, default=0, help="also on a local Dask cluster of N "
                                                        "workers x 1 thread (0: skip)")
    ap.add_argument("--goal", type=float, default=120.0, help="seconds allowed for the run")
    add_json_argument(ap, "design")
    args = ap.parse_args(argv)
    bench = BenchRun(__file__, argv)
    xyz = default_cloud_xyz()
    space = load_space()
    threads = set_threads(None)
    d = Designer(space, xyz)
    rng = np.random.default_rng(0)
    X = space.lower + rng.random((400, len(space.names))) * (space.upper - space.lower)
    P = d.packed(X)
    d.raw(P[:4])  # compile or load the cache
    res = {"threads": threads, "points": len(xyz), "hazard_samples": len(d.hazard)}
    for n_thr in sorted({1, threads}):
        set_threads(n_thr)
        t = time.perf_counter()
        d.raw(P)
        res[f"kernel_designs_per_s_{n_thr}_threads"] = len(P) / (time.perf_counter() - t)
    set_threads(threads)
    t = time.perf_counter()
    for x in X[:4]:
        numpy_check(space.params(x), xyz, d, dense=0)
    res["numpy_designs_per_s"] = 4 / (time.perf_counter() - t)
    res["kernel_over_numpy"] = res[f"kernel_designs_per_s_{threads}_threads"] / res[
        "numpy_designs_per_s"]
    print(f"numpy models: {res['numpy_designs_per_s']:.2f} designs/s; kernel: "
          + ", ".join(f"{res[f'kernel_designs_per_s_{n}_threads']:.0f} designs/s on {n} "
                      f"thread(s)" for n in sorted({1, threads}))
          + f"; kernel / numpy = {res['kernel_over_numpy']:.0f}x")
    cpu0 = time.process_time()
    fr = run_nsga2(Designer(space, xyz), n_designs=args.designs, pop_size=args.pop, seed=0)
    res["nsga2_seconds"] = fr.seconds
    res["nsga2_cpu_seconds"] = time.process_time() - cpu0
    res["nsga2_designs"] = fr.n_evaluated
    res["front_size"] = len(fr.front)
    print(f"NSGA-II, {fr.n_evaluated} designs: {fr.seconds:.1f} s wall "
          f"({fr.n_evaluated / fr.seconds:.0f} designs/s), {res['nsga2_cpu_seconds']:.1f} s CPU "
          f"of this process; front {len(fr.front)} designs")
    if args.dask:
        from falcon_twin.optimize.distributed import local_cluster

        cluster, client = local_cluster(n_workers=args.dask, threads_per_worker=1)
        try:
            dd = Designer(space, xyz, client=client)
            dd.raw(P[:8])  # workers compile or load the cache
            fd = run_nsga2(dd, n_designs=args.designs, pop_size=args.pop, seed=0)
            same = np.array_equal(fd.archive["coverage"], fr.archive["coverage"])
            res["dask_workers"] = args.dask
            res["dask_seconds"] = fd.seconds
            res["dask_over_local"] = fr.seconds / fd.seconds
            res["dask_identical"] = bool(same)
            print(f"Dask, {args.dask} workers x 1 thread: {fd.seconds:.1f} s "
                  f"({fr.seconds / fd.seconds:.2f}x the local run's speed); identical archive: "
                  f"{same}")
        finally:
            import logging

            logging.getLogger("distributed").setLevel(logging.CRITICAL)  # teardown chatter
            client.close()
            cluster.close()
    ok = fr.seconds <= args.goal
    res["goal_seconds"] = args.goal
    res["passed"] = ok
    bench.write(args.json, res, [goal(f"NSGA-II, {fr.n_evaluated} designs, wall time",
                                      fr.seconds, "<=", args.goal, "s")], say=False)
    print(("PASSED" if ok else "FAILED") + f": {fr.n_evaluated} designs in {fr.seconds:.1f} s "
          f"(goal {args.goal:.0f} s); wrote {args.json}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
