"""Experiment library: every experiment as a library function, behind ``experiments/*.py`` and
the ``falcon-twin`` commands (which only parse, call and print).

================== ===========================================================================
module             experiment
================== ===========================================================================
``ellipse``        thesis Fig 19: the ellipse under P, PD and PID force control; the demo
``validate_dynamics``  eq 39 against the lumped and the realistic MJCF
``design_pid``     joint-velocity PI from the linear joint model, checked on the simulator
``force_check``    the force the motors render, pushed in simulation, against eq 21/42
``guidance``       the biopsy plan under every guidance mode with a simulated operator
``tune``           PID gains tuned through GainTuning-v0, checked on held-out references
``optimize``       Algorithm 1 (faithful) and the well-posed optimisation on a pose cloud
``design``         the designer's NSGA-II front, knee pick, robustness and goal verdict
``sysid``          an excitation run recorded, drive parameters and link delay identified
``working_mode``   the generated models' assembly mode, stops and loops under drops and PWM
``observer``       the direction observer for single-channel encoders, measured
``hil_acceptance`` issue 12's acceptance figures on the co-simulation
================== ===========================================================================

Shared pieces: ``common`` (backends, encoders, run outcomes), ``parallel`` (independent runs
over the cores), ``results`` (results folders, strict-JSON ``metrics.json``, ``index.html``).
Each experiment writes a results folder through ``results``. Modules are imported by name
(``falcon_twin.experiments.ellipse``); this package re-exports nothing, so one experiment
never loads another's dependencies. The application layers below (``envs``, ``guidance``,
``optimize``, ``twin``, ``control``) never import this package.
"""
