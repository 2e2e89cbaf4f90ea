"""The NMPC in a process of its own, so a solve never delays the feedback loop.

CasADi's solvers hold Python's GIL for the whole numerical solve (measured
here: a 2 ms sleeper in another thread overshot by up to ~5 ms during 3-4 ms
solves), so a solver *thread* would add a solve time of jitter to the feedback
ticks. :class:`MpcWorker` runs Algorithm 1 step 1 (the nominal NMPC (42)) in a
spawned process with its own :class:`TubeMpcController`; the feedback side
submits the measured state at each sample time t_k and adopts each returned
:class:`NominalPlan` (a plan starts at t_k, so a few ms of transport do not
matter: the feedback evaluates it at its own time). At most one request is in
flight: a sample that comes while the worker is still busy is an overrun
(counted), and the feedback keeps following the previous plan (the "shifted
previous solution" fallback, then the terminal laws past its horizon).

A worker that dies (``alive`` turns False) is replaced by :meth:`MpcWorker.restart`, at most
``max_restarts`` times: the replacement builds its NMPC in the background (cached solver: a few
seconds) while the feedback keeps following the last plan, then the terminal laws past its horizon;
its first solve starts again from ζ̄ = ζ (Algorithm 1's initialisation). When the restarts are used
up the worker stays down and the owner holds (see the controller node).
"""
from __future__ import annotations

import multiprocessing
import queue
import signal
import traceback
from dataclasses import dataclass

from mavts_controller.controller_setup import ControllerSpec, build_tube_mpc
from mavts_controller.scheduling import yield_one_priority
from mavts_controller.state import LoadReference, LoadState

READY = "ready"
STOP_TIMEOUT_S = 5.0
MAX_RESTARTS = 3
"""Restarts of a dead worker before its owner gives up: a worker that keeps dying has a cause a restart
does not remove (e.g. out of memory), and each restart costs a build of the NMPC."""


@dataclass(frozen=True)
class MpcRequest:
    """Solve at sample time ``t_s`` [s] from ``load_state`` toward ``reference``; ``reset`` restarts ζ̄ = ζ."""

    load_state: LoadState
    reference: LoadReference
    t_s: float
    reset: bool = False


@dataclass(frozen=True)
class MpcResult:
    """A plan (``algorithm.NominalPlan``) for ``reference``, or the reason there is none."""

    t_s: float
    plan: object | None
    reference: LoadReference
    error: str = ""


def _serve(spec: ControllerSpec, requests, results) -> None:
    # Ctrl-C reaches the whole process group; the parent node stops the worker
    # through its queue (or the worker ends with its parent: daemon process).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Rate-monotonic order: under SCHED_FIFO the 100 Hz feedback path (plant -> controller -> Swarmlink)
    # must preempt the 10 Hz planner; at equal priority a solve (1.5-6 ms) keeps its core while a
    # control-path process that wakes up waits for a free one. So one priority below the parent.
    yield_one_priority()
    try:
        controller = build_tube_mpc(spec)
    except Exception as error:  # reported to the parent, which refuses to start
        results.put(f"{type(error).__name__}: {error}")
        return
    results.put(READY)
    while True:
        request = requests.get()
        if request is None:
            return
        if request.reset:
            controller.reset()
        try:
            controller.solve_mpc(request.load_state, request.reference, request.t_s)
            results.put(MpcResult(request.t_s, controller.plan, request.reference))
        except ValueError as error:  # e.g. a state or goal outside the admissible set
            results.put(MpcResult(request.t_s, None, request.reference, str(error)))
        except Exception:  # a solver crash must not kill the worker silently
            results.put(MpcResult(request.t_s, None, request.reference, traceback.format_exc(limit=3)))


class MpcWorker:
    """Owner of the NMPC process; all methods are non-blocking except start/stop."""

    def __init__(self, spec: ControllerSpec, max_restarts: int = MAX_RESTARTS) -> None:
        # spawn, not fork: the parent runs DDS threads that a fork would copy mid-flight.
        self._context = multiprocessing.get_context("spawn")
        self._spec = spec
        self.max_restarts = int(max_restarts)
        self.restarts = 0
        self.overruns = 0
        self.build_error = ""
        self._spawn()

    def _spawn(self) -> None:
        self._requests = self._context.Queue()
        self._results = self._context.Queue()
        self._process = self._context.Process(target=_serve, args=(self._spec, self._requests, self._results),
                                              name="mavts_mpc_worker", daemon=True)
        self.in_flight = False
        self.ready = False

    def start(self, timeout_s: float) -> None:
        """Start and wait until the worker has built its NMPC (RuntimeError with its reason otherwise)."""
        self.launch()
        self.wait_ready(timeout_s)

    def launch(self) -> None:
        """Start the worker process without waiting: its build overlaps whatever the owner does next."""
        self._process.start()

    def wait_ready(self, timeout_s: float) -> None:
        """Wait until the launched worker has built its NMPC (RuntimeError with its reason otherwise)."""
        try:
            answer = self._results.get(timeout=timeout_s)
        except queue.Empty:
            self.stop()
            raise RuntimeError(f"the MPC worker did not build its NMPC within {timeout_s} s") from None
        if answer != READY:
            self.stop()
            raise RuntimeError(f"the MPC worker could not build its NMPC: {answer}")
        self.ready = True

    def restart(self) -> bool:
        """Replace a dead worker without waiting for its build; False once ``max_restarts`` are used up.

        The replacement answers :meth:`poll` with nothing until it is ready; :meth:`submit` refuses
        samples until then (not counted as overruns).
        """
        if self._process.is_alive():
            raise RuntimeError("restart() of a worker that is alive (stop it first)")
        if self.restarts >= self.max_restarts:
            return False
        self.restarts += 1
        self._requests.close()
        self._results.close()
        self._spawn()
        self._process.start()
        return True

    @property
    def pid(self) -> int | None:
        """Process id of the worker (None before start)."""
        return self._process.pid

    def submit(self, request: MpcRequest) -> bool:
        """Hand a sample to the worker; False while it is building (not ready) or dead or, an overrun,
        while the previous sample is still solving."""
        if not self.ready or not self._process.is_alive():
            return False
        if self.in_flight:
            self.overruns += 1
            return False
        self._requests.put(request)
        self.in_flight = True
        return True

    def poll(self) -> MpcResult | None:
        """The worker's answer, if one has arrived (a restarted worker's ready signal is taken here)."""
        while True:
            try:
                result = self._results.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):  # a killed worker can leave a torn queue
                return None
            if isinstance(result, MpcResult):
                self.in_flight = False
                return result
            if result == READY:
                self.ready = True
            else:  # a restarted worker that could not build: it has exited
                self.build_error = str(result)

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    def stop(self) -> None:
        if self._process.is_alive():
            try:
                self._requests.put(None)
                self._process.join(STOP_TIMEOUT_S)
            finally:
                if self._process.is_alive():
                    self._process.terminate()
                    self._process.join(STOP_TIMEOUT_S)
        self._requests.close()
        self._results.close()
