"""Compile CasADi Functions to shared libraries once and cache them on disk.

JIT-compiling the NMPC's QP-data function costs seconds to a minute, so the
compiled library is stored under ``$MAVTS_CACHE_DIR`` (default
``~/.cache/mavts``) with a name derived from a SHA-256 of the generated C
source, the CasADi version and the compiler command. Any change of the
problem (horizon, sample time, masses, inertia, number of obstacles) changes
the source and hence the key; run-time parameters (goal, weights, bounds) do
not, because they are inputs of the function.

Concurrent builders are safe: each compiles into a private temporary file and
renames it into place atomically.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

CACHE_ENV_VAR = "MAVTS_CACHE_DIR"
DEFAULT_CACHE_DIR = Path.home() / ".cache" / "mavts"
COMPILER = "gcc"
COMPILER_FLAGS = ("-O1", "-fPIC", "-shared")
"""-O1: about 3x faster to compile than -O3 for these long straight-line
functions, and within a few per cent at run time (measured, docs/nmpc.md)."""
COMPILE_TIMEOUT_S = 600.0


def cache_dir() -> Path:
    """The directory holding compiled solvers (created on demand)."""
    path = Path(os.environ.get(CACHE_ENV_VAR, str(DEFAULT_CACHE_DIR))).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    return path


def compiler_available() -> bool:
    """True when the C compiler used for code generation is on PATH."""
    return shutil.which(COMPILER) is not None


def _generate_source(function: ca.Function) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
        gen.add(function)
        gen.generate(tmp + os.sep)  # a prefix directory: no chdir (not thread-safe)
        return (Path(tmp) / f"{function.name()}.c").read_text()


def cache_key(function: ca.Function) -> tuple[str, str]:
    """(key, C source) of a Function: SHA-256 over source, CasADi version, flags."""
    source = _generate_source(function)
    digest = hashlib.sha256()
    digest.update(source.encode())
    digest.update(ca.__version__.encode())
    digest.update(" ".join((COMPILER,) + COMPILER_FLAGS).encode())
    return digest.hexdigest()[:24], source


def compiled_function(function: ca.Function) -> tuple[ca.Function, bool]:
    """Return ``(external Function, was_cached)`` for ``function``.

    Raises
    ------
    RuntimeError
        When no compiler is available or compilation fails (callers fall back
        to the uncompiled Function).
    """
    if not compiler_available():
        raise RuntimeError(f"compiler {COMPILER!r} not found on PATH")
    key, source = cache_key(function)
    directory = cache_dir()
    library = directory / f"{function.name()}_{key}.so"
    was_cached = library.exists()
    if not was_cached:
        with tempfile.TemporaryDirectory(dir=directory) as tmp:
            c_file = Path(tmp) / f"{function.name()}.c"
            c_file.write_text(source)
            tmp_lib = Path(tmp) / library.name
            cmd = [COMPILER, *COMPILER_FLAGS, str(c_file), "-o", str(tmp_lib), "-lm"]
            result = subprocess.run(cmd, capture_output=True, text=True,
                                    timeout=COMPILE_TIMEOUT_S, check=False)
            if result.returncode != 0:
                raise RuntimeError(f"compiling {function.name()} failed: {result.stderr[-2000:]}")
            os.replace(tmp_lib, library)
    return ca.external(function.name(), str(library)), was_cached
