"""The platform fingerprint a run log records: what decides the last bits of a float result.

The same inputs through the same code give bit-identical floats only on the same numerical
stack: numpy picks its SIMD kernels at import from the CPU (and ``NPY_DISABLE_CPU_FEATURES``),
OpenBLAS picks its kernels from the CPU at load time, and the summation order of a dot product
or a reduction follows the kernel. ``fingerprint()`` records those choices as a flat
``str → str`` mapping (an MCAP metadata record, ``smactl.platform``); ``differences()`` names
the keys in which two fingerprints differ. Replay calls a log "bit-identical on the machine that
wrote it" only when the fingerprints agree and max |Δ| is 0.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.metadata
import pathlib
import platform as _stdlib_platform
from collections.abc import Mapping

import numpy as np

PLATFORM_METADATA = "smactl.platform"  # the MCAP metadata record's name
HASH_KEY = "hash"  # a short digest of every other key, for display

_CORENAME_SYMBOLS = ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                     "openblas_get_corename64_", "openblas_get_corename")


def _cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return _stdlib_platform.processor() or "unknown"


def _numpy_simd() -> tuple[str, str, str]:
    """(baseline, dispatch targets in use, CPU features numpy detected): the dispatch targets
    are the ones the CPU has and ``NPY_DISABLE_CPU_FEATURES`` did not switch off."""
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as mu  # type: ignore[no-redef]
    features: dict[str, bool] = dict(getattr(mu, "__cpu_features__", {}))
    baseline = list(getattr(mu, "__cpu_baseline__", []))
    dispatch = [t for t in getattr(mu, "__cpu_dispatch__", []) if features.get(t)]
    found = sorted(k for k, v in features.items() if v)
    return ",".join(baseline), ",".join(dispatch) or "none", ",".join(found)


def _blas() -> dict[str, str]:
    """The BLAS numpy was built with, and the kernel set (core) OpenBLAS chose on this CPU:
    threadpoolctl's view if installed, else the core name asked of the loaded library."""
    out: dict[str, str] = {}
    try:
        deps = np.show_config(mode="dicts")["Build Dependencies"]["blas"]  # type: ignore[index]
        out["blas"] = f"{deps.get('name', '?')} {deps.get('version', '?')}"
    except Exception:  # a numpy without the dict config: recorded as unknown
        out["blas"] = "unknown"
    try:
        import threadpoolctl

        infos = [i for i in threadpoolctl.threadpool_info() if i.get("user_api") == "blas"]
        if infos:
            out["blas_core"] = ",".join(
                f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}"
                for i in infos)
            return out
    except ImportError:
        pass
    cores = []
    try:
        maps = pathlib.Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        maps = []
    for path in sorted({ln.split()[-1] for ln in maps if "openblas" in ln.lower() and "/" in ln}):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in _CORENAME_SYMBOLS:
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                cores.append(f"{pathlib.Path(path).name.split('-')[0]} {fn().decode()}")
                break
    out["blas_core"] = ",".join(cores) or "unknown"
    return out


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "none"


def fingerprint() -> dict[str, str]:
    """This process's numerical platform as a flat str → str mapping (module docstring)."""
    return dict(_fingerprint())


@functools.lru_cache(maxsize=1)
def _fingerprint() -> dict[str, str]:
    # fixed for the process: numpy reads NPY_DISABLE_CPU_FEATURES once, at import
    baseline, dispatch, found = _numpy_simd()
    fp = {
        "cpu_model": _cpu_model(),
        "machine": _stdlib_platform.machine(),
        "cpu_features": found,
        "numpy": np.__version__,
        "numpy_simd_baseline": baseline,
        "numpy_simd_dispatch": dispatch,
        **_blas(),
        "scipy": _version("scipy"),
        "python": f"{_stdlib_platform.python_implementation()} "
                  f"{_stdlib_platform.python_version()}",
        "smactl": _version("smactl"),
    }
    fp[HASH_KEY] = digest(fp)
    return fp


def digest(fp: Mapping[str, str]) -> str:
    """A 12-hex-digit digest of every key but ``hash``."""
    text = "\n".join(f"{k}={fp[k]}" for k in sorted(fp) if k != HASH_KEY)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def differences(recorded: Mapping[str, str], current: Mapping[str, str]) -> list[str]:
    """The keys (``hash`` aside) whose values differ, missing on either side included."""
    keys = (set(recorded) | set(current)) - {HASH_KEY}
    return sorted(k for k in keys if recorded.get(k) != current.get(k))
