"""The compiled engine for the build backend (pyproject.toml holds everything else).

kb.c (and csvio.c, the CSV rows of kbref.io) is plain C99 with libm, loaded by ctypes (reference/engine/__init__.py), not a Python
extension module; setuptools builds it as one so that a wheel or an sdist install compiles it for
the platform, with the same flags as `make setup` (which runs `setup.py build_ext --inplace`).
Where it cannot be compiled the install goes on without it (``kbref info``: "not built") and kbref
computes on its numpy reference (``kbref.compute``).
"""
from setuptools import Extension, setup

ENGINE = Extension(
    "kbref.engine._kb",
    sources=["reference/engine/kb.c", "reference/engine/csvio.c"],
    depends=["reference/engine/kb.h", "reference/engine/csvio.h"],
    # -std=c99 keeps GCC from contracting a*b + c into an FMA; no -ffast-math: no reassociation
    extra_compile_args=["-O3", "-fno-trapping-math", "-std=c99", "-Wall", "-Wextra"],
    libraries=["m"],
    optional=True,      # no C compiler: kbref installs without the engine and computes on the numpy reference
)

setup(ext_modules=[ENGINE])
