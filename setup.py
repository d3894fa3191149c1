"""Ships the project's files inside the wheel; everything else is in pyproject.toml.

``build_py`` also copies the presets' MJCF files (``models/*.xml``) and the firmware sources
(``firmware/`` less its ``build/`` folder) into the built package as ``falcon_twin/_data/``,
where :mod:`falcon_twin.resources` finds them in an installed package. An editable install
copies nothing: it reads ``models/`` and ``firmware/`` of the checkout.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
# build products and caches are not sources
SKIP = shutil.ignore_patterns("build", "__pycache__", "*.o", "*.a", "*.elf", "*.hex")


class BuildPyWithData(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        data = Path(self.build_lib) / "falcon_twin" / "_data"
        if data.exists():
            shutil.rmtree(data)
        shutil.copytree(ROOT / "firmware", data / "firmware", ignore=SKIP)
        (data / "models").mkdir(parents=True)
        for xml in sorted((ROOT / "models").glob("*.xml")):
            shutil.copy2(xml, data / "models" / xml.name)


setup(cmdclass={"build_py": BuildPyWithData})
