"""Build the optional compiled kernel of the vector env (``backend="compiled"``).

Everything else is in ``pyproject.toml``. The kernel is a plain C shared library loaded with
ctypes by :mod:`flexarm_env.compiled`; if it cannot be built (no C compiler, another platform),
the install goes on without it and the pure-numpy backend, the reference, is the only one.
Beside it, and as optional, the kernel's counting build (``flexarm_env/_kernel_count.cpp``: the same
source compiled as C++ with every double counting its operations, ``flexarm_env/_flops.h``), from
which ``flexarm perf`` takes the floating-point operations of an arm-step; it changes nothing in the
kernel itself.
"""

import platform
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

BASE_FLAGS = ["-O3", "-ffp-contract=off", "-fno-trapping-math", "-std=c99"]
# OpenMP SIMD loops and one clone per x86-64 level, picked at load time (the kernel's cos, sin, expm1 and tanh are
# its own, _elementary.h: no vector math library).
SIMD_FLAGS = ["-fopenmp-simd", "-DFLEXARM_CLONES"]
# The counting build: C++, no vectorization; only its counts matter, not its speed.
COUNT_FLAGS = [
    "-O1",
    "-ffp-contract=off",
    "-fno-trapping-math",
    "-std=c++17",
    "-fno-exceptions",
    "-fno-rtti",
    "-Wno-unknown-pragmas",
]


class OptionalBuildExt(build_ext):
    """Build the kernel with SIMD math where the platform has it, plain otherwise, or skip it."""

    def build_extension(self, ext):
        counting = ext.name == "flexarm_env._kernel_count"
        attempts = [(COUNT_FLAGS, ["m"])] if counting else []
        if not counting and sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
            attempts.append((BASE_FLAGS + SIMD_FLAGS, ["m"]))
        if not counting:
            attempts.append((BASE_FLAGS, ["m"]))
        for flags, libraries in attempts:
            ext.extra_compile_args, ext.libraries = flags, libraries
            try:
                return super().build_extension(ext)
            except Exception as error:  # a compiler or linker failure: try the next, then give up
                last = error
        if counting:
            print(f"flexarm: the kernel's optional counting build was not built ({last}); no flop counts")
        else:
            print(f"flexarm: the optional compiled kernel was not built ({last}); backend='numpy' only")


setup(
    ext_modules=[
        Extension("flexarm_env._kernel", ["flexarm_env/_kernel.c"], optional=True),
        Extension(
            "flexarm_env._kernel_count",
            ["flexarm_env/_kernel_count.cpp"],
            depends=["flexarm_env/_kernel.c", "flexarm_env/_flops.h"],
            optional=True,
        ),
    ],
    cmdclass={"build_ext": OptionalBuildExt},
)
