"""CLI of the guidance area: ``falcon-twin guidance`` (the co-manipulation experiment,
:mod:`falcon_twin.experiments.guidance`) and ``falcon-twin guidance-plan`` (write or check a
biopsy plan). Millimetres on the command line."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from falcon_twin.cli import common as c
from falcon_twin.cli.common import add_robot_argument
from falcon_twin.cli.control import add_live_arguments, live_view
from falcon_twin.experiments.guidance import (
    CENTERS,
    format_report,
    hardware_report,
    run_experiment,
    run_hardware,
    timed_pedal,
)
from falcon_twin.guidance.operator import OperatorConfig
from falcon_twin.guidance.run import MODES, FixtureConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "guidance",
        help="virtual-fixture guidance over a biopsy plan with a simulated operator",
        description="Runs the biopsy plan under every guidance mode (transparent, guidance, "
        "hold, forbidden) on the original and the optimized robot with the same simulated "
        "operator; reports targeting error, time per target, forces and fixture work; writes "
        "metrics.json, plots and run logs to the results folder.",
    )
    add_arguments(p)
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    c.add_robot_argument(parser, None, repeatable=True, shown="original and optimized")
    parser.add_argument("--mode", action="append", choices=MODES, default=None,
                        help="guidance mode (repeatable; default all)")
    parser.add_argument("--plan", default=None, metavar="FILE",
                        help="biopsy plan, TOML or CSV in mm (default: the 12-core template "
                             "about each robot's home position)")
    parser.add_argument("--center", choices=CENTERS, default="home",
                        help="where the 12-core template goes: the robot's home position, or "
                             "the centroid of the (synthetic) biopsy pose cloud in the base "
                             "frame shifted by --cloud-z (default home)")
    parser.add_argument("--cloud-z", type=c.finite_float, default=100.0, metavar="MM",
                        help="the optimisation's z shift of the cloud, mm (eq 45; default 100)")
    parser.add_argument("--targets", type=c.positive_int, default=None, metavar="N",
                        help="run only the first N targets of the plan")
    parser.add_argument("--seed", type=c.nonnegative_int, default=0,
                        help="operator seed (default 0)")
    parser.add_argument("--bias", nargs=3, type=c.finite_float, default=None,
                        metavar=("X", "Y", "Z"),
                        help="operator aiming bias, mm (default 6 -4 5.5)")
    parser.add_argument("--hand-stiffness", type=c.positive_float, default=None,
                        metavar="N_PER_M",
                        help="operator hand stiffness, N/m (default 300)")
    parser.add_argument("--tremor", type=c.nonnegative_float, default=None, metavar="MM",
                        help="tremor RMS per axis, mm (default 0.15)")
    parser.add_argument("--guidance-stiffness", type=c.nonnegative_float, default=None,
                        metavar="N_PER_M",
                        help="guidance field stiffness, N/m (default 3000)")
    parser.add_argument("--guidance-integral", type=c.nonnegative_float, default=None,
                        metavar="N_PER_MS",
                        help="guidance integral gain within the capture radius, N/(m s) "
                             "(default 2e4; 0 = pure spring-damper)")
    c.add_encoder_argument(parser, note="single is the thesis prototype's, unusable for "
                                        "co-manipulation")
    c.add_out_argument(parser, "results/guidance")
    parser.add_argument("--no-run-logs", action="store_true",
                        help="do not write the CSV run logs")
    parser.add_argument("--replay", action="store_true",
                        help="also write meshcat replay pages (guidance run, transparent ghost)")
    parser.add_argument("--backend", default="sim", choices=("sim", "serial", "hil"),
                        help="sim (default: the simulated operator, every mode), serial (the "
                             "same controller on the prototype, one robot and mode, a person at "
                             "the robot; Enter marks a perforation) or hil (the emulated board "
                             "driving the MuJoCo plant, one robot and mode, the simulated "
                             "operator pushing the plant)")
    parser.add_argument("--workers", type=c.positive_int, default=None, metavar="N",
                        help="processes the simulator's runs are spread over (default one per "
                             "core; 1 runs them in turn); the results are the same")
    parser.add_argument("--port", default=None, help="serial port for --backend serial")
    parser.add_argument("--pedal-period", type=c.positive_float, default=None, metavar="S",
                        help="with serial: press the pedal every S seconds instead of Enter; "
                             "with hil: a timed pedal instead of the simulated operator")
    c.add_quiet_argument(parser)


def run_from_args(args: argparse.Namespace) -> int:
    op = OperatorConfig()
    changes = {}
    if args.bias is not None:
        changes["bias"] = tuple(v * 1e-3 for v in args.bias)
    if args.hand_stiffness is not None:
        changes["stiffness"] = args.hand_stiffness
    if args.tremor is not None:
        changes["tremor_rms"] = args.tremor * 1e-3
    op = op.replace(**changes) if changes else op
    fx = FixtureConfig()
    fchanges = {}
    if args.guidance_stiffness is not None:
        fchanges["guidance_stiffness"] = args.guidance_stiffness
    if args.guidance_integral is not None:
        fchanges["guidance_integral"] = args.guidance_integral
    fx = dataclasses.replace(fx, **fchanges) if fchanges else fx
    # --encoder robot: the robot's own encoders, the experiment's "auto"
    args.encoder = "auto" if args.encoder == "robot" else args.encoder
    if args.backend != "sim":
        return _run_on_hardware(args, fx, op)
    with live_view(args) as live:
        report = run_experiment(
            tuple(args.robot or ("original", "optimized")), tuple(args.mode or MODES),
            plan_file=args.plan, n_targets=args.targets, center=args.center,
            cloud_z=args.cloud_z * 1e-3, seed=args.seed, operator=op,
            fixtures=fx, encoder=args.encoder, out=args.out, run_logs=not args.no_run_logs,
            replay=args.replay, progress=None if args.quiet else sys.stderr, live=live,
            workers=args.workers,
        )
    print(format_report(report))
    return 1 if report["status"] == "failed" else 0


def _run_on_hardware(args: argparse.Namespace, fixtures: FixtureConfig,
                     operator: OperatorConfig | None = None) -> int:
    robots, modes = args.robot or ["original"], args.mode or ["guidance"]
    if len(robots) != 1 or len(modes) != 1:
        raise ValueError(f"--backend {args.backend} runs one --robot and one --mode at a time")
    pedal = timed_pedal(args.pedal_period) if args.pedal_period else None
    with live_view(args) as live:
        run, metrics = run_hardware(
            robots[0], modes[0], args.backend, plan_file=args.plan, n_targets=args.targets,
            center=args.center, cloud_z=args.cloud_z * 1e-3, port=args.port, pedal=pedal,
            fixtures=fixtures, operator=operator, seed=args.seed, encoder=args.encoder,
            out=args.out, run_logs=not args.no_run_logs, live=live, progress=sys.stderr)
    print(hardware_report(run, args.backend))
    print(f"results in {metrics['folder']}/")
    return 1 if metrics["status"] == "failed" else 0
