"""MJCF files of the presets (``models/*.xml``) and a numerical comparison of two models.

``MjSpec.to_xml()`` writes about 6 significant digits (NOTES), so a written model is the
generated one rounded: its loops close at ``home`` only to about 1e-7 m
(:data:`XML_MISFIT_BOUND` is the bound the tests hold it to), and two models are compared
numerically with :func:`compare_models` at :data:`XML_RTOL`, never as text.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from falcon_twin import resources
from falcon_twin.model.mjcf import build
from falcon_twin.params import PRESETS, FalconParams

__all__ = [
    "XML_RTOL",
    "XML_MISFIT_BOUND",
    "preset_xml",
    "write_models",
    "compare_models",
]

#: relative tolerance of a written number (6 significant digits)
XML_RTOL = 1e-5
#: largest loop misfit (m) at home of a model read back from its XML
XML_MISFIT_BOUND = 1e-6

# Compiled arrays compared between a written model and the generator's.
_FIELDS = (
    "body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos", "body_iquat",
    "jnt_type", "jnt_axis", "jnt_pos", "jnt_range", "qpos0", "dof_armature", "dof_damping",
    "dof_frictionloss", "eq_type", "eq_obj1id", "eq_obj2id", "eq_solref", "eq_solimp",
    "site_pos", "actuator_gear", "actuator_gainprm", "actuator_biasprm",
    "actuator_forcerange", "actuator_ctrlrange", "key_qpos",
)


def preset_xml(name: str, **build_kwargs) -> str:
    """The MJCF text of preset ``name`` as the generator makes it now."""
    return build(FalconParams.preset(name), **build_kwargs).to_xml()


def __getattr__(name: str):
    # MODELS_DIR: the folder of the presets' MJCF files, looked up when read
    # (falcon_twin.resources.models_dir: the installed copy or the checkout's models/)
    if name == "MODELS_DIR":
        return resources.models_dir()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def write_models(out_dir: str | Path | None = None, presets=None) -> list[Path]:
    """Write ``<preset>.xml`` for each preset (default all) into ``out_dir``; returns paths.
    ``out_dir`` None: the checkout's ``models/`` (an installed package's copy is not
    rewritten: outside a checkout ``out_dir`` is required)."""
    if out_dir is None:
        root = resources.checkout_root()
        if root is None:
            raise ValueError("out_dir is required outside a falcon-twin checkout (the "
                             "installed models/ belong to the package): pass a folder")
        out_dir = root / "models"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in sorted(PRESETS) if presets is None else presets:
        path = out / f"{name}.xml"
        path.write_text(preset_xml(name))
        paths.append(path)
    return paths


def compare_models(a: mujoco.MjModel, b: mujoco.MjModel, rtol: float = XML_RTOL,
                   atol: float = 1e-8) -> list[str]:
    """Names (with the largest difference) of the compiled fields where two models differ
    beyond ``rtol``/``atol``, or whose sizes differ; empty when they agree."""
    problems = []
    for size in ("nq", "nv", "nbody", "njnt", "neq", "nu", "nsite", "nkey"):
        if getattr(a, size) != getattr(b, size):
            problems.append(f"{size}: {getattr(a, size)} != {getattr(b, size)}")
    if problems:
        return problems
    for name in ("timestep", "integrator", "solver", "disableflags", "enableflags"):
        if getattr(a.opt, name) != getattr(b.opt, name):
            problems.append(f"opt.{name}: {getattr(a.opt, name)} != {getattr(b.opt, name)}")
    if not np.allclose(a.opt.gravity, b.opt.gravity, rtol=rtol, atol=atol):
        problems.append(f"opt.gravity: {a.opt.gravity} != {b.opt.gravity}")
    for name in _FIELDS:
        x, y = np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float)
        if name.endswith("quat"):  # q and -q are one rotation
            x = x * np.sign(x[..., :1] + (x[..., :1] == 0))
            y = y * np.sign(y[..., :1] + (y[..., :1] == 0))
        if not np.allclose(x, y, rtol=rtol, atol=atol):
            problems.append(f"{name}: max difference {np.max(np.abs(x - y)):.3g}")
    return problems
