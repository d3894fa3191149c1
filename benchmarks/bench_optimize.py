"""Benchmark of Algorithm 1's evaluation: the numba kernel against the numpy reference.

Prints evaluations per second (one evaluation = one cloud point's inverse model and eq 44 for
one parameter set) of the fast kernel (falcon_twin.optimize.kernel) and of the plain numpy
reference on falcon_twin.kinematics (falcon_twin.optimize.reference), measured in the same
run in faithful mode (no joint ranges), their ratio, and the times of the two full Table 2
passes (196,020 sets x 10,954 points, default SYNTHETIC cloud): faithful (no joint ranges)
and well-posed (joint ranges, working mode, det margin, 1/cond(J) where the coverage can be
met), each beside the time the reference would take at its measured rate. It also checks that
kernel and reference agree on every point count and to 1e-9 relative on the cost for the
reference's sample of sets.

Goals on this 2-core machine when quiet: faithful <= 8 s, well-posed <= 12 s (wall). Wall time
depends on what else runs: the load average at the start and the CPU time of this process
per thread are printed beside it (on a busy machine the wall time can be twice the CPU time
per thread). A missed goal prints FAILED with the figures and exits 1.

    .venv/bin/python benchmarks/bench_optimize.py [--sets 40] [--threads 2] [--no-full]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from benchrun import BenchRun, add_json_argument, goal

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize import TABLE2, grid_search
from falcon_twin.optimize.kernel import evaluate_designs, set_threads
from falcon_twin.optimize.reference import design_params, reference_terms
from falcon_twin.params import FalconParams


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=int, default=40, help="Table 2 designs for the reference")
    ap.add_argument("--threads", type=int, default=None, help="kernel threads (default all)")
    ap.add_argument("--no-full", action="store_true", help="skip the full Table 2 run")
    add_json_argument(ap, "optimize")
    ap.add_argument("--goal-faithful", type=float, default=8.0,
                    help="wall-time goal of the faithful Table 2 pass, s (default 8)")
    ap.add_argument("--goal-wellposed", type=float, default=12.0,
                    help="wall-time goal of the well-posed Table 2 pass, s (default 12)")
    args = ap.parse_args(argv)
    bench = BenchRun(__file__, argv)
    threads = set_threads(args.threads)
    base = FalconParams.preset("original")
    xyz = default_cloud_xyz()
    n = len(xyz)
    designs = TABLE2.points().reshape(-1, TABLE2.z.size, 6)[:, 0, :5]
    rng = np.random.default_rng(0)
    sample = designs[rng.choice(len(designs), args.sets, replace=False)]
    zs = TABLE2.z

    load = os.getloadavg()[0]
    fl = dict(joint_limits=False)  # faithful mode
    evaluate_designs(base, xyz, sample[:2], zs, **fl)  # compile (or load the cache)
    evaluate_designs(base, xyz, sample[:2], zs, wellposed=True)
    # ... and the extended-precision path, on a Table 2 set near a parallel singularity
    evaluate_designs(base, xyz, [[0.15, 0.14, 0.03, 0.14, 0.02]], [0.1], **fl)
    t = time.perf_counter()
    out = evaluate_designs(base, xyz, sample, zs, **fl)
    t_kernel_sample = time.perf_counter() - t

    t = time.perf_counter()
    ref = [[reference_terms(design_params(base, *d), xyz, z, wellposed=False, **fl)
            for z in zs] for d in sample]
    t_ref = time.perf_counter() - t
    evals = sample.shape[0] * zs.size * n
    counts_equal = all(out.reached[i, j] == ref[i][j].reached
                       for i in range(len(sample)) for j in range(zs.size))
    rel = max((abs(out.sum_w[i, j] - ref[i][j].sum_w) / abs(ref[i][j].sum_w)
               for i in range(len(sample)) for j in range(zs.size) if ref[i][j].sum_w),
              default=0.0)
    # The reference's well-posed rate (joint ranges, det A_r, cond(J)) on part of the sample.
    few = sample[:max(2, len(sample) // 4)]
    t = time.perf_counter()
    for d in few:
        p = design_params(base, *d)
        for z in zs:
            reference_terms(p, xyz, z, wellposed=True, joint_limits=True)
    ref_wp_rate = few.shape[0] * zs.size * n / (time.perf_counter() - t)
    # A larger kernel sample for a steadier rate (the reference sample is small).
    big = designs[rng.choice(len(designs), 3000, replace=False)]
    c0, t = time.process_time(), time.perf_counter()
    evaluate_designs(base, xyz, big, zs, **fl)
    t_big, c_big = time.perf_counter() - t, time.process_time() - c0
    kernel_rate = big.shape[0] * zs.size * n / t_big
    ref_rate = evals / t_ref
    result = {
        "threads": threads,
        "points": n,
        "kernel_evals_per_s": kernel_rate,
        "kernel_evals_per_cpu_s": big.shape[0] * zs.size * n / c_big,
        "kernel_sample_evals_per_s": evals / t_kernel_sample,
        "reference_evals_per_s": ref_rate,
        "reference_wellposed_evals_per_s": ref_wp_rate,
        "ratio": kernel_rate / ref_rate,
        "reference_sets": int(sample.shape[0] * zs.size),
        "counts_equal": bool(counts_equal),
        "max_rel_cost_difference": rel,
    }
    print(f"load average at start: {load:.2f} on {os.cpu_count()} cores")
    print(f"faithful kernel ({threads} threads): {kernel_rate:.3g} evaluations/s "
          f"({result['kernel_evals_per_cpu_s']:.3g} per CPU second)")
    print(f"numpy reference (1 thread): {ref_rate:.3g} evaluations/s faithful, "
          f"{ref_wp_rate:.3g} well-posed")
    print(f"ratio kernel / reference: {result['ratio']:.0f}x")
    print(f"agreement on {result['reference_sets']} sets: counts equal {counts_equal}, "
          f"max relative cost difference {rel:.2e}")
    failed = []
    if not args.no_full:
        evals = TABLE2.size * n
        for mode, goal_s, rate in (("faithful", args.goal_faithful, ref_rate),
                                 ("wellposed", args.goal_wellposed, ref_wp_rate)):
            c0, t = time.process_time(), time.perf_counter()
            res = grid_search(base, TABLE2, xyz, mode=mode)
            wall, cpu = time.perf_counter() - t, time.process_time() - c0
            result[f"table2_{mode}"] = {
                "joint_limits": res.joint_limits, "wall_s": wall, "cpu_s": cpu,
                "cpu_per_thread_s": cpu / threads, "evals_per_s": evals / wall,
                "reference_estimate_s": evals / rate, "goal_wall_s": goal_s}
            print(f"Table 2 {mode} (joint ranges {'on' if res.joint_limits else 'off'}; "
                  f"{TABLE2.size:,} sets x {n:,} points = {evals:.3g}): {wall:.2f} s wall, "
                  f"{cpu:.2f} s CPU = {cpu / threads:.2f} s per thread; the numpy reference at "
                  f"its {mode} rate: {evals / rate:.3g} s ({evals / rate / wall:.0f}x)")
            if wall > goal_s:
                failed.append(f"Table 2 {mode} took {wall:.2f} s wall > goal {goal_s:g} s "
                              f"(CPU per thread {cpu / threads:.2f} s, load average at start "
                              f"{load:.2f})")
    if not (counts_equal and rel <= 1e-9):
        failed.append(f"kernel and reference disagree: counts equal {counts_equal}, max "
                      f"relative cost difference {rel:.2e} > 1e-9")
    result["failed"] = failed
    bench.write(args.json, result, [
        goal(f"full Table 2, {mode} pass, wall time", p["wall_s"], "<=", p["goal_wall_s"], "s")
        for mode in ("faithful", "wellposed") if (p := result.get(f"table2_{mode}"))])
    for f in failed:
        print(f"FAILED: {f}")
    return result


if __name__ == "__main__":
    sys.exit(1 if main()["failed"] else 0)
