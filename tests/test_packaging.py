"""``pip install .`` works: the wheel carries the models, the firmware sources and py.typed, and
an installed copy (not the checkout) builds a preset's model and finds and builds its firmware.

falcon_twin/resources.py is the one home of the project's file locations; the checkout keeps
its layout (models/, firmware/, firmware/build).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import textwrap
import zipfile
from pathlib import Path

import pytest

import falcon_twin
from falcon_twin import resources
from falcon_twin.params import PRESETS

ROOT = Path(__file__).resolve().parents[1]
# what a source tree needs to build the wheel (setup.py copies models/ and firmware/ in)
SOURCES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "falcon_twin", "models",
           "firmware")
FIRMWARE_FILES = ("Makefile", "core/protocol.h", "core/controller.cpp", "avr/hal_avr.cpp",
                  "sketch/falcon_fw.ino", "sim/falcon_sim.c", "sim/falcon_cosim.c",
                  "sim/cosim.mk", "tests/plant_motor.c")


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> Path:
    """A copy of the source tree (so no build/ of the checkout is reused)."""
    src = tmp_path_factory.mktemp("src")
    skip = shutil.ignore_patterns("build", "__pycache__", "*.egg-info", "*.pyc")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=skip)
        else:
            shutil.copy2(path, src / name)
    return src


@pytest.fixture(scope="module")
def wheel(sources, tmp_path_factory) -> Path:
    """The wheel built from the copy of the sources."""
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(sources), "--no-deps",
         "--no-build-isolation", "--no-index", "-q", "-w", str(out)],
        capture_output=True, text=True)
    assert proc.returncode == 0, f"pip wheel failed:\n{proc.stdout}\n{proc.stderr}"
    (path,) = out.glob("falcon_twin-*.whl")
    return path


def test_wheel_contents(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert wheel.name.startswith(f"falcon_twin-{falcon_twin.__version__}-"), wheel.name
    assert "falcon_twin/py.typed" in names
    assert "falcon_twin/resources.py" in names
    for preset in PRESETS:
        assert f"falcon_twin/_data/models/{preset}.xml" in names, preset
    for rel in FIRMWARE_FILES:
        assert f"falcon_twin/_data/firmware/{rel}" in names, rel
    # sources only: no build products of the checkout, no tests or caches
    assert not [n for n in names if "/build/" in n or n.endswith((".elf", ".hex", ".o"))]
    assert not [n for n in names
                if n.startswith(("tests/", "experiments/", "benchmarks/", "models/"))]
    assert not [n for n in names if "__pycache__" in n]
    meta = zipfile.ZipFile(wheel).read(
        f"falcon_twin-{falcon_twin.__version__}.dist-info/METADATA").decode()
    assert f"Version: {falcon_twin.__version__}\n" in meta  # one version string
    assert re.search(r"^Requires-Dist: mujoco\[sysid\]>=4", meta, re.M), "MuJoCo 4 bound"


def test_sdist_carries_what_the_wheel_copies(sources, tmp_path):
    """MANIFEST.in: a wheel built from the sdist gets the models and the firmware too."""
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from setuptools import build_meta; "
         "print(build_meta.build_sdist(sys.argv[1]))", str(tmp_path)],
        cwd=sources, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    with tarfile.open(tmp_path / proc.stdout.split()[-1]) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert {"setup.py", "MANIFEST.in", "falcon_twin/py.typed"} <= names
    assert {f"models/{p}.xml" for p in PRESETS} <= names
    assert {f"firmware/{rel}" for rel in FIRMWARE_FILES} <= names
    assert not [n for n in names if n.startswith("firmware/build")]


# Run by a Python that sees the installed copy and the venv's packages, never the checkout.
_CHECK = textwrap.dedent("""
    import json, os, sys
    sys.path[:0] = [os.environ["T_TARGET"], os.environ["T_SITE"]]
    import mujoco
    import falcon_twin
    from falcon_twin import resources
    from falcon_twin.backends.emulator import run_make
    from falcon_twin.cli import main
    from falcon_twin.model import build
    from falcon_twin.model.files import compare_models
    from falcon_twin.params import FalconParams

    out = {"file": falcon_twin.__file__, "sys_path": sys.path,
           "checkout": str(resources.checkout_root())}
    written = mujoco.MjModel.from_xml_path(str(resources.model_file("novint")))
    out["model_problems"] = compare_models(build(FalconParams.preset("novint")).compile(),
                                           written)
    out["firmware"] = str(resources.firmware_dir())
    out["build"] = str(resources.firmware_build_dir())
    proc = run_make("build/plant_motor")
    out["make"] = [proc.returncode, proc.stdout + proc.stderr]
    out["plant_motor"] = os.path.isfile(os.path.join(out["build"], "plant_motor"))
    out["model_write"] = main(["model", "write"])  # no checkout: --out is required
    import contextlib, importlib.metadata, io
    text = io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.suppress(SystemExit):
        main(["--version"])
    out["versions"] = [falcon_twin.__version__, importlib.metadata.version("falcon_twin"),
                       text.getvalue().strip()]
    os.environ[resources.FIRMWARE_ENV] = os.environ["T_BAD"]
    try:
        resources.firmware_dir()
        out["error"] = None
    except resources.ResourceNotFoundError as exc:
        out["error"] = str(exc)
    print(json.dumps(out))
""")


def _run_installed(wheel: Path, tmp_path: Path, script: str, timeout: float) -> dict:
    """Installs ``wheel`` with ``--target`` and runs ``script`` in a Python that sees that copy
    and the venv's packages only (cwd elsewhere, user cache in ``tmp_path``); its last line of
    output, JSON."""
    target = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
         "--target", str(target), str(wheel)], capture_output=True, text=True)
    assert proc.returncode == 0, f"pip install --target failed:\n{proc.stdout}\n{proc.stderr}"
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
           "XDG_CACHE_HOME": str(tmp_path / "cache"), "T_TARGET": str(target),
           "T_SITE": sysconfig.get_paths()["purelib"], "T_BAD": str(work)}
    # -I: no PYTHON* variables, no script folder; -S: no site, so the checkout's editable
    # finder (a .pth in the venv) is not loaded and the copy in `target` is the one imported
    proc = subprocess.run([sys.executable, "-I", "-S", "-c", script], capture_output=True,
                          text=True, cwd=work, env=env, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_installed_wheel_outside_the_checkout(wheel, tmp_path):
    out = _run_installed(wheel, tmp_path, _CHECK, timeout=120)
    target = tmp_path / "site"
    assert Path(out["file"]).is_relative_to(target), out["file"]
    assert not [p for p in out["sys_path"] if p and Path(p).resolve() == ROOT]
    assert out["checkout"] == "None"
    assert out["model_problems"] == []
    firmware = Path(out["firmware"])
    assert firmware == target / "falcon_twin" / "_data" / "firmware"
    # built into the user cache, never into the installed package
    assert Path(out["build"]) == tmp_path / "cache" / "falcon-twin" / (
        f"firmware-{falcon_twin.__version__}")
    assert out["make"][0] == 0, out["make"][1]
    assert out["plant_motor"]
    assert not (firmware / "build").exists()
    assert out["model_write"] == 2
    version = falcon_twin.__version__
    assert out["versions"] == [version, version, f"falcon-twin {version}"]
    assert resources.FIRMWARE_ENV in out["error"] and str(tmp_path / "elsewhere") in out["error"]


_EMULATOR = textwrap.dedent("""
    import json, os, sys
    sys.path[:0] = [os.environ["T_TARGET"], os.environ["T_SITE"]]
    from falcon_twin import resources
    from falcon_twin.backends.emulator import EmulatedBoard, firmware_elf
    from falcon_twin.backends.hil import build_cosim

    cosim = build_cosim()  # every firmware variant, falcon_sim and falcon_cosim
    with EmulatedBoard(speed=0, build=False) as board:
        state = board.state()
    print(json.dumps({"build": str(resources.firmware_build_dir()), "cosim": str(cosim),
                      "elf": str(firmware_elf(115200, encoder="quadrature")),
                      "motors": len(state["motors"]), "t": state["t"]}))
""")


@pytest.mark.slow
def test_installed_wheel_builds_and_runs_the_emulator(wheel, tmp_path):
    """The whole firmware build from the shipped sources (13-26 s measured here, by the load)
    and the emulated board on it."""
    out = _run_installed(wheel, tmp_path, _EMULATOR, timeout=480)
    build = tmp_path / "cache" / "falcon-twin" / f"firmware-{falcon_twin.__version__}"
    assert Path(out["build"]) == build
    assert Path(out["cosim"]) == build / "falcon_cosim" and Path(out["cosim"]).is_file()
    assert Path(out["elf"]) == build / "falcon_fw_115200_quad.elf"
    assert Path(out["elf"]).is_file() and (build / "falcon_sim").is_file()
    assert out["motors"] == 3 and out["t"] >= 0  # the board answered


def test_checkout_layout():
    assert resources.checkout_root() == ROOT
    assert resources.models_dir() == ROOT / "models"
    assert resources.model_file("original") == ROOT / "models" / "original.xml"
    assert resources.firmware_dir() == ROOT / "firmware"
    assert resources.firmware_build_dir() == ROOT / "firmware" / "build"


def test_missing_files_are_named(monkeypatch, tmp_path):
    with pytest.raises(resources.ResourceNotFoundError, match="no MJCF file for preset 'nope'"):
        resources.model_file("nope")
    monkeypatch.setenv(resources.FIRMWARE_ENV, str(tmp_path))
    with pytest.raises(resources.ResourceNotFoundError) as err:
        resources.firmware_dir()
    assert resources.FIRMWARE_ENV in str(err.value) and str(tmp_path) in str(err.value)
    assert "Makefile" in str(err.value)
    (tmp_path / "build").mkdir()
    monkeypatch.setenv(resources.BUILD_ENV, str(tmp_path / "build"))
    assert resources.firmware_build_dir() == (tmp_path / "build").resolve()


def test_missing_toolchain_is_named(monkeypatch, tmp_path):
    from falcon_twin.backends.emulator import TOOLCHAIN_PACKAGES, EmulatorError, ensure_built

    monkeypatch.setenv("PATH", str(tmp_path))  # no make, no avr-gcc
    with pytest.raises(EmulatorError, match="missing make, avr-gcc") as err:
        ensure_built()
    assert TOOLCHAIN_PACKAGES in str(err.value)


def test_one_home_for_project_paths():
    """No module but falcon_twin/resources.py finds project files from its own location."""
    offenders = []
    for path in sorted((ROOT / "falcon_twin").rglob("*.py")):
        if path.name == "resources.py":
            continue
        text = path.read_text(encoding="utf-8")
        if re.search(r"Path\(__file__\)|\.parents\[\d\]|os\.path\.dirname\(__file__\)", text):
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f"use falcon_twin.resources instead: {offenders}"
