"""Tune the PID force-control gains through FalconTwin/GainTuning-v0 (original, optimized).

Same as ``falcon-twin tune`` (``--help`` lists the options; ``--workers N`` or ``--scheduler
tcp://host:port`` say where the evaluations run); run from the repository root,
results in ``results/tune/`` (``gains_<robot>.toml`` per robot, ``metrics.json``). The ellipse
experiment takes a gains file through ``falcon_twin.envs.gains.load_gains``.
"""

import sys

from falcon_twin import cli


def main(argv: list[str] | None = None) -> int:
    return cli.main(["tune", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
