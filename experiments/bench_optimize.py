"""Benchmark of Algorithm 1's evaluation: the numba kernel against the numpy reference.

Prints evaluations per second (one evaluation = one cloud point's IGM, joint-limit test and
eq 44 for one parameter set) of the fast kernel (falcon_twin.optimize.kernel) and of the plain
numpy reference on falcon_twin.kinematics (falcon_twin.optimize.reference), measured in the
same run, their ratio, and the time of the full Table 2 grid (196,020 sets x 10,954 points)
on the default (SYNTHETIC) cloud. It also checks that the two agree on every point count and
to 1e-9 relative on the cost for the reference's sample of sets.

Wall time depends on what else runs on the machine; CPU time of this process is printed
beside it (on a busy 2-core machine the wall time can be twice the CPU time / 2).

    .venv/bin/python experiments/bench_optimize.py [--sets 40] [--threads 2] [--no-full]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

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
    ap.add_argument("--out", default="results/bench_optimize.json")
    args = ap.parse_args(argv)
    threads = set_threads(args.threads)
    base = FalconParams.preset("original")
    xyz = default_cloud_xyz()
    n = len(xyz)
    designs = TABLE2.points().reshape(-1, TABLE2.z.size, 6)[:, 0, :5]
    rng = np.random.default_rng(0)
    sample = designs[rng.choice(len(designs), args.sets, replace=False)]
    zs = TABLE2.z

    evaluate_designs(base, xyz, sample[:2], zs)  # compile (or load the cache)
    t = time.perf_counter()
    out = evaluate_designs(base, xyz, sample, zs)
    t_kernel_sample = time.perf_counter() - t

    t = time.perf_counter()
    ref = [[reference_terms(design_params(base, *d), xyz, z, wellposed=False) for z in zs]
           for d in sample]
    t_ref = time.perf_counter() - t
    evals = sample.shape[0] * zs.size * n
    counts_equal = all(out.reached[i, j] == ref[i][j].reached
                       for i in range(len(sample)) for j in range(zs.size))
    rel = max((abs(out.sum_w[i, j] - ref[i][j].sum_w) / abs(ref[i][j].sum_w)
               for i in range(len(sample)) for j in range(zs.size) if ref[i][j].sum_w),
              default=0.0)
    # A larger kernel sample for a steadier rate (the reference sample is small).
    big = designs[rng.choice(len(designs), 3000, replace=False)]
    c0, t = time.process_time(), time.perf_counter()
    evaluate_designs(base, xyz, big, zs)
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
        "ratio": kernel_rate / ref_rate,
        "reference_sets": int(sample.shape[0] * zs.size),
        "counts_equal": bool(counts_equal),
        "max_rel_cost_difference": rel,
    }
    print(f"kernel ({threads} threads): {kernel_rate:.3g} evaluations/s "
          f"({result['kernel_evals_per_cpu_s']:.3g} per CPU second)")
    print(f"numpy reference (1 thread): {ref_rate:.3g} evaluations/s")
    print(f"ratio kernel / reference: {result['ratio']:.0f}x")
    print(f"agreement on {result['reference_sets']} sets: counts equal {counts_equal}, "
          f"max relative cost difference {rel:.2e}")
    if not args.no_full:
        c0, t = time.process_time(), time.perf_counter()
        grid_search(base, TABLE2, xyz)
        wall, cpu = time.perf_counter() - t, time.process_time() - c0
        result.update({"table2_wall_s": wall, "table2_cpu_s": cpu,
                       "table2_evals_per_s": TABLE2.size * n / wall})
        result["table2_cpu_per_thread_s"] = cpu / threads
        print(f"full Table 2 ({TABLE2.size:,} sets x {n:,} points = {TABLE2.size * n:.3g}): "
              f"{wall:.2f} s wall, {cpu:.2f} s CPU ({TABLE2.size * n / wall:.3g} evaluations/s)")
        print(f"  CPU / threads = {cpu / threads:.2f} s: the wall time to expect when nothing "
              "else runs on the machine")
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
