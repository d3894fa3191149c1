"""CLI of the control area: ``ellipse``, ``validate-dynamics``, ``design-pid``,
``force-check``.

Each command is a thin front end over :mod:`falcon_twin.experiments`; the experiment modules
(and their heavy imports) load only when their command runs.
"""

from __future__ import annotations

import argparse

from falcon_twin.cli.common import (
    add_encoder_argument,
    add_out_argument,
    add_quiet_argument,
    add_robot_argument,
    finite_float,
    ms,
    nonnegative_int,
    positive_float,
    positive_int,
)

# --encoder robot is the experiments' "preset" (the robot's own encoders)
_ENCODER = {"quadrature": "quadrature", "robot": "preset"}


def _backend(parser: argparse.ArgumentParser, choices=("sim", "serial", "hil")) -> None:
    parser.add_argument("--backend", default="sim", choices=choices,
                        help="sim (MuJoCo, default), serial (the Arduino prototype) or hil "
                             "(the real firmware emulated, driving the MuJoCo plant)")
    if "serial" in choices:
        parser.add_argument("--port", default=None, help="serial port for --backend serial")


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live`` and ``--live-host``: watch the run in a browser
    (:mod:`falcon_twin.replay.live`)."""
    parser.add_argument("--live", action="store_true",
                        help="stream the running robot to a meshcat page (URL printed at "
                             "start), paced to the wall clock on sim and hil")
    parser.add_argument("--live-host", default="127.0.0.1", metavar="ADDRESS",
                        help="address the live page's server listens on (default 127.0.0.1: "
                             "this machine only)")


def live_view(args):
    """For ``--live``: a :class:`~falcon_twin.replay.live.LiveView` (opened by ``with``), else
    a null context yielding None."""
    from falcon_twin.replay.live import optional

    return optional(getattr(args, "live", False),
                    host=getattr(args, "live_host", "127.0.0.1"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ellipse", help="thesis Fig 19: the ellipse under P, PD and PID force control",
        description="Without --robot: the original robot under P, PD and PID, then the "
                    "optimized robot under P and PID. With one: P, PD and PID on it.")
    add_robot_argument(p, None, shown="the original, then the optimized robot")
    add_out_argument(p, "results/ellipse")
    _backend(p)
    p.add_argument("--periods", type=positive_float, default=1.0,
                   help="ellipse turns (1 turn = 12.6 s)")
    p.add_argument("--control-period-ms", type=positive_float, default=None, metavar="MS",
                   help="control period, ms (default 1 on the simulator, 2 on the "
                        "co-simulation, 5 over serial)")
    add_quiet_argument(p)
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="PID gains file written by 'falcon-twin tune' (default: hand-tuned)")
    add_encoder_argument(p, ("quadrature", "robot"),
                         note="quadrature: 1280 counts/turn, plus one case on the prototype's "
                              "single-channel encoders with the host's direction observer; "
                              "robot: every case on the robot's own encoders (the board's "
                              "latch alone)")
    add_live_arguments(p)
    p.set_defaults(func=_ellipse)

    p = sub.add_parser("validate-dynamics",
                       help="eq 39 against the lumped (bound 1 %%) and realistic MJCF")
    add_robot_argument(p)
    add_out_argument(p, "results/validate_dynamics")
    _backend(p, choices=("sim",))
    p.add_argument("--duration", type=positive_float, default=3.0, help="s of excitation")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the multi-sine phases")
    add_quiet_argument(p)
    p.set_defaults(func=_validate)

    p = sub.add_parser("design-pid",
                       help="joint-velocity PI from the linear joint model, vs the simulator")
    add_robot_argument(p)
    add_out_argument(p, "results/design_pid")
    _backend(p)
    p.add_argument("--phase-margin", type=positive_float, default=60.0, help="deg (default 60)")
    p.add_argument("--gain-margin", type=positive_float, default=10.0, help="dB (default 10)")
    add_encoder_argument(p, ("quadrature", "robot"),
                         note="quadrature: 1280 counts/turn; robot: the robot's own (the "
                              "prototype's single channel runs away under gravity)")
    p.add_argument("--mass-model", default="realistic", choices=("realistic", "lumped"),
                   help="simulated robot (lumped: no dry friction, the linear model's case)")
    p.set_defaults(func=_design)

    p = sub.add_parser("force-check",
                       help="the force the motors render, pushed in simulation vs eq 21/42")
    add_robot_argument(p)
    add_out_argument(p, "results/force_check")
    p.add_argument("--poses", type=positive_int, default=4,
                   help="covered poses of the cloud to push at (default 4)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the pose draw")
    p.add_argument("--cloud-z", type=finite_float, default=None, metavar="MM",
                   help="mm, the cloud's mounting offset along z (eq 45; default the robot "
                        "file's mount_z, 100 for the presets)")
    p.add_argument("--probe-payload", action="store_true",
                   help="carry the TRUS probe's mass (probe_mass) at the platform, as the "
                        "designer counts it")
    add_quiet_argument(p)
    p.set_defaults(func=_force_check)


def _ellipse(args) -> int:
    from falcon_twin.experiments import ellipse

    # the co-simulation at 1 ms oscillates (P e-stops, PID 2.5 mm RMSE); at 2 ms it tracks
    # as the simulator does (docs: twin.md, honest results)
    dt = ms(args.control_period_ms) or {"sim": 1e-3, "hil": 2e-3}.get(args.backend, 5e-3)
    params = args.robot
    robot = params.name if params is not None else None
    presets = (robot,) if robot is not None else ("original", "optimized")
    gains = None
    if args.gains:
        from falcon_twin.envs.gains import load_gains

        gains = load_gains(args.gains, robot=robot)
    cases = ellipse.default_cases(presets, gains=gains, encoders=_ENCODER[args.encoder])
    with live_view(args) as live:
        metrics = ellipse.run_experiment(args.out, cases=cases, params=params,
                                         backend=args.backend, port=args.port,
                                         periods=args.periods, control_period=dt,
                                         progress=not args.quiet, live=live)
    print(ellipse.format_report(metrics))
    return 1 if metrics["status"] == "failed" else 0


def _validate(args) -> int:
    from falcon_twin.experiments import validate_dynamics

    metrics = validate_dynamics.run(args.robot, args.out, duration=args.duration,
                                    seed=args.seed, progress=not args.quiet)
    print(validate_dynamics.format_report(metrics))
    return 0 if metrics["lumped"]["passed"] else 1


def _design(args) -> int:
    from falcon_twin.experiments import design_pid

    metrics = design_pid.run_experiment(args.robot, args.out,
                                        phase_margin=args.phase_margin,
                                        gain_margin=args.gain_margin, backend=args.backend,
                                        port=args.port, encoders=_ENCODER[args.encoder],
                                        mass_model=args.mass_model)
    print(design_pid.format_report(metrics))
    return 1 if metrics["status"] == "failed" else 0


def _force_check(args) -> int:
    from falcon_twin.experiments import force_check

    cloud_z = None if args.cloud_z is None else args.cloud_z * 1e-3
    params = args.robot
    payload = params.probe_mass if args.probe_payload else 0.0
    metrics = force_check.run_experiment(params, args.out, n_poses=args.poses,
                                         seed=args.seed, cloud_z=cloud_z, payload=payload,
                                         progress=not args.quiet)
    print(force_check.format_report(metrics))
    return 1 if metrics["status"] == "failed" else 0
