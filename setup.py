"""The compiled parts of the simulation's control interval (src/gaitpredict/_native.c; needs a C
compiler). Everything else about the package is in pyproject.toml."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("gaitpredict._native", ["src/gaitpredict/_native.c"],
                             extra_compile_args=["-O3", "-ffp-contract=off"])])
