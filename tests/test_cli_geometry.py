import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.cli import main


def test_ik_prints_degrees(capsys):
    assert main(["ik", "0", "0", "110", "--robot", "novint"]) == 0
    out = capsys.readouterr().out
    th1 = np.degrees(kinematics.inverse(FalconParams.preset("novint"), [0, 0, 0.11]).theta1)
    assert f"{th1[0]:9.4f}" in out and "theta3" in out


def test_ik_unreachable_is_a_clear_message(capsys):
    assert main(["ik", "0", "0", "400"]) == 2
    err = capsys.readouterr().err
    assert "unreachable" in err and "leg" in err and "400.000" in err


def test_fk_inverts_ik(capsys):
    th1 = np.degrees(kinematics.inverse(FalconParams.preset("original"), [0.01, 0.02, 0.12]).theta1)
    assert main(["fk", *map(str, th1)]) == 0
    out = capsys.readouterr().out
    values = [float(v) for v in out.split("platform [mm]:")[1].split()]
    assert values == pytest.approx([10.0, 20.0, 120.0], abs=1e-4)


def test_params_show_and_write(tmp_path, capsys):
    assert main(["params", "show", "optimized"]) == 0
    assert "a = 140.0" in capsys.readouterr().out
    out = tmp_path / "opt.toml"
    assert main(["params", "write", "optimized", str(out)]) == 0
    assert FalconParams.load(out) == FalconParams.preset("optimized")
    assert main(["ik", "0", "0", "200", "--robot", str(out)]) == 0
    with pytest.raises(SystemExit) as e:  # refused by the argument's type: exit 2
        main(["params", "show", "nonsense"])
    assert e.value.code == 2 and "neither a preset" in capsys.readouterr().err


def test_workspace_plot_and_extents(tmp_path, capsys):
    png = tmp_path / "workspace.png"
    assert main(["workspace", "--robot", "original", "--robot", "optimized",
                 "--out", str(tmp_path), "--spacing", "8"]) == 0
    out = capsys.readouterr().out
    assert png.stat().st_size > 10_000
    assert out.count("thesis:") == 2 and "optimized" in out
    # the usable workspace never extends behind the base
    z_line = [line for line in out.splitlines() if "ours:" in line][0]
    z_min = float(z_line.split("z [")[1].split(",")[0])
    assert z_min > 0


@pytest.mark.parametrize("command", ["ik", "fk"])
def test_help_and_missing_argument_do_not_crash(command, capsys):
    """Python 3.11's argparse crashed on the tuple metavar of a three-value positional."""
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    with pytest.raises(SystemExit) as e:
        main([command, "1", "2"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "required" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as e:
        main([command, "1", "2", "nan"])
    assert e.value.code == 2
    assert "must be finite" in capsys.readouterr().err
