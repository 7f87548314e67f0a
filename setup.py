"""Only what pyproject.toml cannot say: the test files of derivations/ stay out of the wheel.

derivations/ keeps its tests beside the code (pytest collects them from the repository); a wheel
installs the package as navsym.derivations without them.
"""

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPy(build_py):
    def find_package_modules(self, package, package_dir):
        modules = super().find_package_modules(package, package_dir)
        return [m for m in modules if not m[1].startswith("test_")]


setup(cmdclass={"build_py": BuildPy})
