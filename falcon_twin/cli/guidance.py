"""CLI of the guidance area: ``falcon-twin guidance`` (the co-manipulation experiment) and
``falcon-twin guidance-plan`` (write or check a biopsy plan). Millimetres on the command line."""

from __future__ import annotations

import argparse

from falcon_twin.cli.common import add_robot_argument


def register(sub: argparse._SubParsersAction) -> None:
    from falcon_twin.guidance.experiment import add_arguments, run_from_args

    p = sub.add_parser(
        "guidance",
        help="virtual-fixture guidance over a biopsy plan with a simulated operator",
        description="Runs the biopsy plan under every guidance mode (transparent, guidance, "
        "hold, forbidden) on the original and the optimized robot with the same simulated "
        "operator; reports targeting error, time per target, forces and fixture work; writes "
        "metrics.json, plots and run logs to the results folder.",
    )
    add_arguments(p)
    from falcon_twin.cli.control import add_live_arguments

    add_live_arguments(p)
    p.set_defaults(func=run_from_args)

    q = sub.add_parser("guidance-plan", help="write the 12-core template or check a plan file")
    add_robot_argument(q)
    q.add_argument("--check", default=None, metavar="FILE",
                   help="plan file (TOML or CSV, mm) to validate against the robot")
    q.add_argument("--write", default=None, metavar="FILE",
                   help="write the 12-core template about the robot's home (.toml, with the "
                        "default forbidden regions, or .csv)")
    q.set_defaults(func=_plan)


def _plan(args: argparse.Namespace) -> int:
    from falcon_twin.guidance.plan import BiopsyPlan, load_plan, twelve_core, validate_plan
    from falcon_twin.guidance.run import default_regions

    params = args.robot
    if args.check is None and args.write is None:
        raise ValueError("guidance-plan needs --check FILE or --write FILE")
    if args.write is not None:
        plan = validate_plan(twelve_core(params=params), params)
        if str(args.write).lower().endswith(".toml"):  # with the default forbidden regions
            plan = BiopsyPlan(plan.targets, plan.name, regions=tuple(default_regions(plan)))
        plan.save(args.write)
        print(f"wrote {len(plan)} targets ({len(plan.regions)} forbidden regions) to "
              f"{args.write}")
    if args.check is not None:
        plan = validate_plan(load_plan(args.check), params)
        print(f"plan {plan.name!r}: all {len(plan)} targets usable by robot {params.name!r}"
              f"{f', outside its {len(plan.regions)} forbidden regions' if plan.regions else ''}")
        for t in plan:
            print(f"  {t.name:<14} {t.position_mm}")
    return 0
