"""The system-identification experiments of the digital twin: record an excitation run
(``falcon-twin excite``) and identify the drive parameters and the link delay from it
(``falcon-twin sysid``).

:func:`run_excite` builds the backend (the co-simulated firmware with a plant that may differ
from the nominal robot, or the prototype over serial) and runs
:func:`falcon_twin.twin.excite.run_excitation`; :func:`run_sysid` fits the log
(:func:`falcon_twin.twin.sysid.identify`), replays it open loop before and after
(:func:`~falcon_twin.twin.sysid.before_after`) and writes the folder: ``identified.toml``,
``sysid.json``, ``report.md``, the replays and their compare reports, and ``index.html``
(:func:`write_sysid_index`). Times in s.
"""

from __future__ import annotations

import logging
from pathlib import Path

from tqdm import tqdm

from falcon_twin.backends.hil import HilBackend
from falcon_twin.backends.serial import SerialBackend
from falcon_twin.experiments.results import write_index
from falcon_twin.logs import RunLog
from falcon_twin.params import FalconParams
from falcon_twin.twin import sysid
from falcon_twin.twin.excite import run_excitation

__all__ = ["run_excite", "run_sysid", "write_sysid_index", "EXCITE_BACKENDS"]

EXCITE_BACKENDS = ("hil", "serial")


def run_excite(params: FalconParams, out: str | Path, *, backend: str = "hil",
               port: str | None = None, plant_params: FalconParams | None = None,
               link_delay: float = 0.0, episodes: int = 16, seed: int = 1,
               control_period: float = 5e-3, progress: bool = False) -> Path:
    """Record an excitation run of the nominal robot ``params`` to the run log ``out``:
    ``episodes`` open-loop PWM episodes from rest on the lower stops (seeded by ``seed``) at
    ``control_period`` s. ``backend`` ``"hil"``: the firmware co-simulated with the plant
    ``plant_params`` (default ``params``) behind a link of ``link_delay`` s; ``"serial"``: the
    prototype on ``port``. ``progress``: a tqdm bar of the control periods on stderr. Returns
    the log's path."""
    if backend not in EXCITE_BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(EXCITE_BACKENDS)}, got "
                         f"{backend!r}")
    if backend == "hil":
        robot = HilBackend(params, plant_params=plant_params or params, link_delay=link_delay,
                           mode="pwm", control_period=control_period)
    else:
        if port is None:
            raise ValueError("--backend serial needs --port (for example /dev/ttyACM0)")
        robot = SerialBackend(port, params, mode="pwm", control_period=control_period)
    with robot:
        return run_excitation(robot, out, episodes=episodes, seed=seed, backend=backend,
                              progress=progress)


def run_sysid(log, out: str | Path, *, params: FalconParams | None = None,
              max_iters: int = 20, initial: str = "stops", progress: bool = False) -> dict:
    """Identify the drive parameters and link delay from the excitation run ``log`` (a
    RunLog or its path) starting from ``params`` (None: the log's own), at most ``max_iters``
    optimiser iterations, every episode starting from ``initial`` (``"stops"`` or
    ``"measured"``); write the folder ``out``. Returns ``{"result", "comparison",
    "report"}``: the :class:`~falcon_twin.twin.sysid.SysidResult`, the open-loop replay
    RMSE before and after (:func:`~falcon_twin.twin.sysid.before_after`), the report's path
    and ``optimizer_log``, the file that holds the optimiser's per-iteration lines and
    mujoco.sysid's warnings (``progress``: a tqdm bar of the iterations on stderr). A log
    that is not an excitation run raises ``ValueError``."""
    if not isinstance(log, RunLog):
        log = RunLog.load(log)
    if log.meta.get("experiment") != "sysid-excitation" and not log.meta.get("episodes"):
        raise ValueError(f"{log.path} is not an excitation run (its experiment: "
                         f"{log.meta.get('experiment')!r}); record one with falcon-twin excite")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    chatter = out / "optimizer.log"  # the optimiser's per-iteration lines, not stdout
    budget = max(3, max_iters // 2) + max_iters  # stage 1 + stage 2 (sysid.identify)
    with chatter.open("w", encoding="utf-8") as file, _IterationBar(
            file, budget, progress) as stream:
        # mujoco.sysid's warnings (logging) go to the same file, not the terminal
        handler = logging.StreamHandler(file)
        handler.setFormatter(logging.Formatter("%(levelname)s:%(name)s: %(message)s"))
        root = logging.getLogger()
        root.addHandler(handler)
        try:
            result = sysid.identify(log, params=params, max_iters=max_iters, initial=initial,
                                    output=stream)
        finally:
            root.removeHandler(handler)
    summary = sysid.before_after(log, result, out)
    report = sysid.write_report(result, out, comparison=summary)
    write_sysid_index(out, result, summary)
    return {"result": result, "comparison": summary, "report": report,
            "optimizer_log": chatter}


class _IterationBar:
    """A text stream for the optimiser's lines: writes them to ``file`` and advances a tqdm
    bar (stderr) by one per ``iter:`` line; none unless ``progress``."""

    def __init__(self, file, total: int, progress: bool) -> None:
        self.file = file
        self.bar = tqdm(total=total, desc="sysid", unit="iter") if progress else None

    def write(self, text: str) -> int:
        if self.bar is not None:
            self.bar.update(text.count("iter:"))
        return self.file.write(text)

    def flush(self) -> None:
        self.file.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()


def write_sysid_index(out, result, summary: dict) -> Path:
    """``index.html`` of a sysid folder: the parameters and links to its reports."""
    out = Path(out)
    rows = [{"parameter": f, "nominal": getattr(result.nominal, f),
             "identified": getattr(result.params, f), "factor": result.factors[kind]}
            for kind, f in sysid._FACTORS.items()]
    rows.append({"parameter": "link delay [ms]", "identified": result.delay * 1e3})
    return write_index(out, title="sysid: drive parameters and link delay identified from a log",
                       metrics=summary, tables={"parameters": rows}, plots=[],
                       links=[f"{d}/report.html" for d in ("compare_before", "compare_after")
                              if (out / d / "report.html").is_file()])
