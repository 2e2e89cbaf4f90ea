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

``BufferedCall`` evaluates a (compiled or not) Function on fixed numpy arrays,
without the per-call DM conversions, for the small Functions called every tick.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import casadi as ca
import numpy as np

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
            result = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S, check=False,
                                    preexec_fn=None if os.sched_getscheduler(0) == os.SCHED_OTHER
                                    else _compile_at_normal_priority)
            if result.returncode != 0:
                raise RuntimeError(f"compiling {function.name()} failed: {result.stderr[-2000:]}")
            os.replace(tmp_lib, library)
    return ca.external(function.name(), str(library)), was_cached


def _compile_at_normal_priority() -> None:
    """In the compiler's child: SCHED_OTHER, as any build job.

    A node on the control path runs under SCHED_FIFO, and a child inherits it: a
    compile of many seconds at real-time priority takes whole cores from every
    normal-priority process (the recorder, the operator, the other nodes' start-up)
    for as long as it runs.
    """
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


class BufferedCall:
    """Calls a CasADi Function through its FunctionBuffer on fixed numpy arrays (dense inputs and outputs).

    ``function(x, ...)`` from Python converts every argument to a DM and each result
    back, which costs more than the compiled code itself for small Functions called
    every tick (the plant's control period: ~90 us of conversions on ~30 us of work);
    the buffer evaluates on the arrays' memory in place and gives the same numbers.

    ``fresh_workspace``: a new buffer (zeroed work vector) for every evaluation, as a
    DM call has. Needed for CasADi's HPIPM interface, whose answer to a QP otherwise
    depends on the QPs solved before it (measured); ~10 us a call.

    A call holds a lock from writing the inputs to copying the outputs, so threads may
    share one (the controller's MPC and feedback threads do); ``evaluate`` on the raw
    ``inputs``/``outputs`` is for one thread only.
    """

    def __init__(self, function: ca.Function, fresh_workspace: bool = False) -> None:
        self.inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._function = function
        self._fresh_workspace = fresh_workspace
        self._lock = threading.Lock()
        self._bind()

    def _bind(self) -> None:
        self._buffer, self._evaluate = self._function.buffer()
        for i, arr in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(arr))

    def share_input(self, index: int, array: np.ndarray) -> None:
        """Read input ``index`` from ``array``'s memory from now on (e.g. another call's output:
        chained Functions then pass sparse nonzeros without a copy or a DM)."""
        if array.dtype != np.float64 or array.ndim != 1 or not array.flags.c_contiguous:
            raise ValueError("a shared input must be a contiguous float64 vector")
        if array.size != self.inputs[index].size:
            raise ValueError(f"input {index} has {self.inputs[index].size} entries, the array {array.size}")
        self.inputs[index] = array
        self._buffer.set_arg(index, memoryview(array))

    def evaluate(self) -> None:
        """Evaluate on the current contents of ``inputs`` into ``outputs`` (no copies)."""
        if self._fresh_workspace:
            self._bind()
        self._evaluate()

    def stats(self) -> dict:
        """The Function's statistics of the last evaluation (e.g. a QP solver's ``success``)."""
        return self._buffer.stats()

    def __call__(self, *args: np.ndarray) -> "np.ndarray | tuple[np.ndarray, ...]":
        """The output for ``args`` (flat nonzeros), as a new array; a tuple of them for several outputs."""
        if len(args) != len(self.inputs):
            raise ValueError(f"{len(args)} arguments, the Function takes {len(self.inputs)}")
        flats = [np.ravel(value) for value in args]
        for i, (arr, flat) in enumerate(zip(self.inputs, flats)):
            if flat.size != arr.size:  # no silent broadcasting: CasADi rejected this too
                raise ValueError(f"argument {i} has {flat.size} entries, expected {arr.size}")
        with self._lock:
            for arr, flat in zip(self.inputs, flats):
                arr[:] = flat
            self.evaluate()
            if len(self.outputs) == 1:
                return self.outputs[0].copy()
            return tuple(out.copy() for out in self.outputs)
