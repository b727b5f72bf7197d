"""Package data that lives outside the packages: the shipped model and the default configs.

Everything else is in pyproject.toml. ``models/`` and ``configs/`` sit at the
repository root (the commands and docs use those paths in a checkout); a
wheel gets copies in ``depthskel/_shipped/`` where
:func:`depthskel.resources.shipped` finds them.
"""

import runpy
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
# one list, read from the module that finds them again (no package import at build time)
SHIPPED = runpy.run_path(str(ROOT / "depthskel" / "resources.py"))["SHIPPED_FILES"]


class BuildPyWithShipped(build_py):
    """``build_py`` that also copies :data:`SHIPPED` into ``depthskel/_shipped/``."""

    def run(self):
        super().run()
        target = Path(self.build_lib) / "depthskel" / "_shipped"
        for name in SHIPPED:
            src = ROOT / name
            if src.is_dir():
                for f in sorted(src.rglob("*.toml")):
                    dst = target / f.relative_to(ROOT)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(f, dst)
            elif src.is_file():
                (target / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, target / name)


setup(cmdclass={"build_py": BuildPyWithShipped})
