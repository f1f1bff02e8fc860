"""Build the optional compiled kernel of the vector env (``backend="compiled"``).

Everything else is in ``pyproject.toml``. The kernel is a plain C shared library loaded with
ctypes by :mod:`flexarm_env.compiled`; if it cannot be built (no C compiler, another platform),
the install goes on without it and the pure-numpy backend, the reference, is the only one.
"""

import platform
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

BASE_FLAGS = ["-O3", "-ffp-contract=off", "-fno-trapping-math", "-std=c99"]
# glibc's vector math library (libmvec) and one clone per x86-64 level, picked at load time.
SIMD_FLAGS = ["-fopenmp-simd", "-DFLEXARM_LIBMVEC", "-DFLEXARM_CLONES"]


class OptionalBuildExt(build_ext):
    """Build the kernel with SIMD math where the platform has it, plain otherwise, or skip it."""

    def build_extension(self, ext):
        attempts = []
        if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
            attempts.append((BASE_FLAGS + SIMD_FLAGS, ["mvec", "m"]))
        attempts.append((BASE_FLAGS, ["m"]))
        for flags, libraries in attempts:
            ext.extra_compile_args, ext.libraries = flags, libraries
            try:
                return super().build_extension(ext)
            except Exception as error:  # a compiler or linker failure: try the next, then give up
                last = error
        print(f"flexarm: the optional compiled kernel was not built ({last}); backend='numpy' only")


setup(
    ext_modules=[Extension("flexarm_env._kernel", ["flexarm_env/_kernel.c"], optional=True)],
    cmdclass={"build_ext": OptionalBuildExt},
)
