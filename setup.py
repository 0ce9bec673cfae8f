"""The compiled kernels of the simulation's control interval (src/gaitpredict/_native.c). Optional:
without a C compiler the build warns and goes on, and gaitpredict.kernels runs their numpy
formulations (the same results, slower). Everything else about the package is in pyproject.toml."""

import sys

from setuptools import Extension, setup

setup(ext_modules=[Extension("gaitpredict._native", ["src/gaitpredict/_native.c"],
                             extra_compile_args=["-O3", "-ffp-contract=off"],
                             # dlopen: in libc from glibc 2.34, in libdl before
                             libraries=["dl"] if sys.platform.startswith("linux") else [], optional=True)])
