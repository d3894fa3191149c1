"""Where the project's files are: the presets' MJCF files and the firmware sources.

The one home of "where is ``models/``, where is ``firmware/``": every module that needs a
project file asks here, none walks up from its own ``__file__``.

Two layouts are supported:

* **installed** (``pip install .``, a wheel): the build copies ``models/*.xml`` and the
  firmware sources (``firmware/`` without ``build/``) into the package as
  ``falcon_twin/_data/models`` and ``falcon_twin/_data/firmware`` (``setup.py``), found with
  :mod:`importlib.resources`. The firmware's build products (ELFs, the simavr hosts) go to a
  user cache folder, ``$XDG_CACHE_HOME/falcon-twin/firmware-<version>`` (default
  ``~/.cache``), never into the installed package.
* **checkout** (the repository, an editable install): ``models/`` and ``firmware/`` beside the
  package, and the build products in ``firmware/build`` as before.

Two environment variables override the search: :data:`FIRMWARE_ENV`
(``FALCON_TWIN_FIRMWARE``) names a firmware source folder (one holding ``Makefile`` and
``core/``, e.g. the ``firmware/`` of another checkout), :data:`BUILD_ENV`
(``FALCON_TWIN_BUILD``) the folder the firmware is built into. A file that is not found raises
:class:`ResourceNotFoundError`, which names what is missing and every place that was searched.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

from falcon_twin import __version__

__all__ = [
    "BUILD_ENV",
    "FIRMWARE_ENV",
    "ResourceNotFoundError",
    "checkout_root",
    "firmware_build_dir",
    "firmware_dir",
    "model_file",
    "models_dir",
]

#: environment variable naming a firmware source folder (overrides the shipped copy)
FIRMWARE_ENV = "FALCON_TWIN_FIRMWARE"
#: environment variable naming the folder the firmware and its emulator hosts are built into
BUILD_ENV = "FALCON_TWIN_BUILD"
# files that make a folder a firmware source tree (what the Makefile and cosim.mk build from)
_FIRMWARE_MARKERS = ("Makefile", "core/protocol.h", "sim/cosim.mk")


class ResourceNotFoundError(FileNotFoundError):
    """A project file (a model, the firmware sources) was found in none of its places."""


def _package_dir() -> Path:
    """The folder of the imported ``falcon_twin`` package (a real folder: make and MuJoCo need
    paths, so a zipped install is not supported)."""
    root = importlib.resources.files("falcon_twin")
    if not isinstance(root, Path):
        raise ResourceNotFoundError(
            f"falcon_twin is not installed as plain files ({root!r}): install it unzipped")
    return root


def _bundled(name: str) -> Path:
    """``falcon_twin/_data/<name>`` (what the wheel ships; absent in a checkout)."""
    return _package_dir() / "_data" / name


def checkout_root() -> Path | None:
    """The repository checkout the package is imported from (its ``pyproject.toml`` beside
    the ``falcon_twin`` folder), or None for an installed package."""
    root = _package_dir().parent
    pyproject = root / "pyproject.toml"
    if pyproject.is_file() and 'name = "falcon_twin"' in pyproject.read_text(encoding="utf-8"):
        return root
    return None


def _not_found(what: str, looked: list[str], hint: str) -> ResourceNotFoundError:
    return ResourceNotFoundError(
        f"{what} not found; looked in: {'; '.join(looked)}. {hint}")


def models_dir() -> Path:
    """The folder of the presets' MJCF files (``<preset>.xml``): the shipped copy, else the
    checkout's ``models/``."""
    looked = []
    for place in (_bundled("models"), _checkout_path("models")):
        if place is None:
            continue
        if place.is_dir():
            return place
        looked.append(str(place))
    raise _not_found("the presets' MJCF folder (models/)", looked,
                     "Reinstall falcon_twin from a wheel or run from a checkout; "
                     "`falcon-twin model write --out DIR` writes the files anew")


def model_file(preset: str) -> Path:
    """``<preset>.xml`` of :func:`models_dir` (the MJCF that ``falcon-twin model write``
    writes; :func:`falcon_twin.model.files.preset_xml` makes the same text in memory)."""
    path = models_dir() / f"{preset}.xml"
    if not path.is_file():
        names = sorted(p.stem for p in models_dir().glob("*.xml"))
        raise ResourceNotFoundError(
            f"no MJCF file for preset {preset!r} ({path}); the folder holds: {', '.join(names)}")
    return path


def _checkout_path(name: str) -> Path | None:
    root = checkout_root()
    return None if root is None else root / name


def _is_firmware(folder: Path) -> bool:
    return all((folder / marker).is_file() for marker in _FIRMWARE_MARKERS)


def firmware_dir() -> Path:
    """The firmware source folder (``Makefile``, ``core/``, ``avr/``, ``sketch/``, ``sim/``,
    ``tests/``): ``$FALCON_TWIN_FIRMWARE`` if set, else the shipped copy, else the
    checkout's ``firmware/``."""
    env = os.environ.get(FIRMWARE_ENV)
    if env:
        folder = Path(env).expanduser()
        if _is_firmware(folder):
            return folder.resolve()
        raise ResourceNotFoundError(
            f"${FIRMWARE_ENV} is {env!r}, which is not a falcon-twin firmware folder "
            f"(it needs {', '.join(_FIRMWARE_MARKERS)}); point it at the firmware/ folder "
            f"of a falcon-twin checkout, or unset it to use the copy installed with the package")
    looked = []
    for place in (_bundled("firmware"), _checkout_path("firmware")):
        if place is None:
            continue
        if _is_firmware(place):
            return place
        looked.append(str(place))
    raise _not_found(
        "the firmware sources (firmware/: Makefile, core/, sim/)", looked,
        f"Set ${FIRMWARE_ENV} to the firmware/ folder of a falcon-twin checkout, or reinstall "
        f"falcon_twin from a wheel (it ships them)")


def _cache_home() -> Path:
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg).expanduser() if xdg else Path.home() / ".cache"


def firmware_build_dir() -> Path:
    """The folder the firmware ELFs and the emulator hosts (``falcon_sim``, ``falcon_cosim``)
    are built into: ``$FALCON_TWIN_BUILD`` if set; for the shipped sources a user cache folder
    (``$XDG_CACHE_HOME/falcon-twin/firmware-<version>``, default ``~/.cache``), so nothing is
    written into the installed package; otherwise ``build/`` inside :func:`firmware_dir`."""
    env = os.environ.get(BUILD_ENV)
    if env:
        return Path(env).expanduser().resolve()
    source = firmware_dir()
    bundled = _bundled("firmware")
    if bundled.is_dir() and source == bundled:
        return _cache_home() / "falcon-twin" / f"firmware-{__version__}"
    return source / "build"
