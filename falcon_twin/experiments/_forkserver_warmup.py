"""Imported by the forkserver of :func:`falcon_twin.experiments.tune.process_pool` before it forks
the workers: one short GainTuning-v0 segment there compiles the per-period kernels once, and
every worker inherits them (the plant's kernel calls MuJoCo through ctypes pointers and cannot
be cached on disk, so each worker would otherwise compile it again on its first task)."""

from falcon_twin.experiments.tune import warm_up

warm_up()
