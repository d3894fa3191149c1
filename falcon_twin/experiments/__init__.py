"""Experiment library: the functions behind ``experiments/*.py`` and the CLI.

Each module runs one experiment headless and writes a results folder (metrics JSON, the run's
data, PNG plots). Modules are imported by name (``falcon_twin.experiments.ellipse``); this
package re-exports nothing, so one area's experiment never loads another's dependencies.
"""
