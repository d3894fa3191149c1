"""models/*.xml are what the generator produces now; the CLI writes and shows them."""

from __future__ import annotations

import mujoco
import pytest

from falcon_twin.cli import main
from falcon_twin.model import build, loop_misfit, names
from falcon_twin.model.files import (
    MODELS_DIR,
    XML_MISFIT_BOUND,
    compare_models,
    preset_xml,
    write_models,
)
from falcon_twin.params import PRESETS, FalconParams


def _misfit_at_home(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    return loop_misfit(model, data)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_models_folder_is_up_to_date(preset):
    path = MODELS_DIR / f"{preset}.xml"
    assert path.is_file(), f"{path} missing: run `falcon-twin model write`"
    written = mujoco.MjModel.from_xml_path(str(path))
    generated = build(FalconParams.preset(preset)).compile()
    problems = compare_models(generated, written)
    assert not problems, f"{path} is stale ({problems}): run `falcon-twin model write`"
    # 6 significant digits in the file: the loops close to XML_MISFIT_BOUND, not exactly
    assert _misfit_at_home(written) < XML_MISFIT_BOUND


def test_compare_models_sees_a_small_change():
    params = FalconParams.preset("original")
    a = build(params).compile()
    b = build(params.replace(b=params.b + 1e-4)).compile()
    assert compare_models(a, b)
    assert not compare_models(a, mujoco.MjModel.from_xml_string(preset_xml("original")))
    rk4 = build(params, integrator="rk4").compile()
    assert any("integrator" in p for p in compare_models(a, rk4))


def test_cli_write_and_show(tmp_path, capsys):
    assert main(["model", "write", "--out", str(tmp_path), "--robot", "novint"]) == 0
    assert (tmp_path / "novint.xml").is_file()
    assert not list(tmp_path.glob("original.xml"))
    assert main(["model", "show", "original"]) == 0
    out = capsys.readouterr().out
    assert "DOF left by the loops: 3" in out
    assert "18 equality rows of rank 15" in out
    assert "workspace extents" in out
    assert main(["model", "show", "optimized", "--probe"]) == 0
    assert "DOF left by the loops: 5" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:  # refused by the argument's type
        main(["model", "show", "no-such-preset"])
    assert e.value.code == 2 and "neither a preset" in capsys.readouterr().err


def test_write_models_returns_the_paths(tmp_path):
    paths = write_models(tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"{n}.xml" for n in PRESETS)
