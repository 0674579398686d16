"""512-bit vectors for the numba kernels on AVX-512 processors.

LLVM's x86 back end prefers 256-bit vectors on AVX-512 processors (its tuning feature
``prefer-256-bit``, on for Skylake-X and every later Intel core), so by default the kernels'
loops over the rules use half the vector registers' width. On this project's development
machine (an AVX-512 Xeon) the loops over θ are bound by their multiply-adds, and with 512-bit
vectors the whole control step runs about 5 % faster (README, Performance). Numba compiles for
the host's feature string (``numba.config.CPU_FEATURES``, from ``NUMBA_CPU_FEATURES`` when that
is set); :func:`prefer_512_bit_vectors` adds ``-prefer-256-bit`` to it before numba makes its CPU
code generator, which it does once per process, at the first ``@njit`` function defined.
``neurofuzzy/__init__.py`` calls it before any of the package's modules is imported.

The choice is the process's, not only neurofuzzy's: other numba code compiled in the same
process gets the same preference. It is left alone

- when ``NUMBA_CPU_FEATURES`` is set (the user's choice wins; set it to the host's features,
  ``llvmlite.binding.get_host_cpu_features().flatten()``, to keep 256-bit vectors),
- on processors without AVX-512 (``+avx512f`` not in the host's features),
- when numba's code generator already exists (numba code was defined before neurofuzzy was
  imported): the kernels then compile for numba's own features, with the same results up to the
  order of the vectorised sums.

Results depend on the vector width at rounding level only (the order of the partial sums of the
vectorised dot products), as they already depend on the machine's instruction set.
"""
from __future__ import annotations

import os

FLAG = "-prefer-256-bit"


def prefer_512_bit_vectors() -> bool:
    """Ask numba's CPU code generator for 512-bit vectors where that applies (see the module's
    docstring); returns whether numba's code generator compiles with them."""
    from numba.core import codegen, config
    from numba.core.registry import cpu_target

    if os.environ.get("NUMBA_CPU_FEATURES") is None and config.CPU_FEATURES is None:
        features = codegen.get_host_cpu_features()
        if "+avx512f" in features.split(","):
            config.CPU_FEATURES = f"{features},{FLAG}"
            if not in_use(cpu_target):  # the generator existed before: leave numba's setting as it was
                config.CPU_FEATURES = None
    return in_use(cpu_target)


def in_use(cpu_target=None) -> bool:
    """Whether numba's CPU code generator compiles with 512-bit vectors preferred (makes the
    generator if it does not exist yet)."""
    if cpu_target is None:
        from numba.core.registry import cpu_target
    features = cpu_target.target_context.codegen().magic_tuple()[2]
    return FLAG in features.split(",")


def describe() -> str:
    """One phrase for benchmark headers: which vector width numba's code generator prefers."""
    return "512-bit preferred" if in_use() else "LLVM's default width"
