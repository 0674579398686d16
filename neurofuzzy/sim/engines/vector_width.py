"""512-bit vectors for the numba kernels on AVX-512 processors.

LLVM's x86 back end prefers 256-bit vectors on Intel's AVX-512 cores (its tuning feature
``prefer-256-bit``), so by default the kernels' loops over the rules fill half of each vector
register. On this project's development machine (an AVX-512 Xeon) the pass over θ is bound by
its multiply-adds, and with 512-bit vectors a batched simulation does 5 to 8 % more robot-steps
per second on one thread, while ``ControlStep`` (one control step per call) is about 6 % slower
(``docs/performance.md``). LLVM's tuning for AMD's AVX-512 cores (Zen 4, Zen 5) already fills
512-bit registers without the setting (checked on a Zen 5 EPYC: the tests' dot product runs in
``zmm`` registers either way). Numba compiles for the host's feature string, or
``numba.config.CPU_FEATURES`` when that is set (from ``NUMBA_CPU_FEATURES`` or
``.numba_config.yaml``); :func:`prefer_512_bit_vectors` sets it to the host's features plus
``-prefer-256-bit`` before numba makes its CPU code generator, which it does once per process,
at the first ``@njit`` function defined. :func:`.jit.load` calls it just before the package's
first numba module is defined (never at import).

The choice is the process's, not only neurofuzzy's: other numba code compiled in the same
process gets the same preference. It is left alone

- when ``NUMBA_CPU_FEATURES`` is set, or numba's configured features are (the user's choice
  wins; set it to the host's features, ``llvmlite.binding.get_host_cpu_features().flatten()``,
  to keep LLVM's default),
- on processors without AVX-512 (``+avx512f`` not in the host's features; with
  ``NUMBA_CPU_NAME=generic`` numba's host features are empty),
- when numba's code generator already exists (numba code was defined before neurofuzzy was
  imported): the kernels then compile for numba's own features.

Results depend on the vector width at rounding level only (the order of the partial sums of the
vectorised dot products), as they already depend on the machine's instruction set. The numba
cache keeps the two widths' machine code apart (its index key holds the code generator's
features).
"""
from __future__ import annotations

import os

_FLAG = "-prefer-256-bit"


def features_with_512_bit_vectors(host_features: str, configured: str | None) -> str | None:
    """The feature string to give numba, or None to leave its setting alone: the host's features
    (``"+avx,+avx512f,…"``) plus ``-prefer-256-bit`` when nothing is configured and the host has
    AVX-512."""
    if configured is not None or "+avx512f" not in host_features.split(","):
        return None
    return f"{host_features},{_FLAG}"


def prefer_512_bit_vectors() -> bool:
    """Ask numba's CPU code generator for 512-bit vectors where that applies (see the module's
    docstring). Returns whether the generator compiles with them (for tests and benchmarks)."""
    from numba.core import codegen, config
    from numba.core.registry import cpu_target

    configured = os.environ.get("NUMBA_CPU_FEATURES", config.CPU_FEATURES)
    features = features_with_512_bit_vectors(codegen.get_host_cpu_features(), configured)
    if features is not None:
        config.CPU_FEATURES = features
        if not in_use(cpu_target):  # the generator existed before: leave numba's setting as it was
            config.CPU_FEATURES = None
    return in_use(cpu_target)


def in_use(target=None) -> bool:
    """Whether numba's CPU code generator compiles with 512-bit vectors preferred. Makes the
    generator if it does not exist yet (``target``: numba's CPU target, by default the global one)."""
    return _FLAG in _features(target)


def avx512_target(target=None) -> bool:
    """Whether numba's CPU code generator compiles for a processor with AVX-512 (``+avx512f`` in
    its features, whatever the preferred vector width). Makes the generator if it does not exist
    yet (``target``: numba's CPU target, by default the global one)."""
    return "+avx512f" in _features(target)


def _features(target) -> list[str]:
    """The features numba's CPU code generator compiles for (made if it does not exist yet)."""
    if target is None:
        from numba.core.registry import cpu_target as target
    return target.target_context.codegen().magic_tuple()[2].split(",")


def describe() -> str:
    """One phrase for benchmark headers: which vector width numba's code generator prefers. Makes
    the package's choice first (:func:`prefer_512_bit_vectors`), so that a header printed before
    any kernel compiles does not make the generator with numba's own setting."""
    return "512-bit preferred" if prefer_512_bit_vectors() else "LLVM's default width"
