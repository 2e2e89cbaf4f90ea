"""Where a campaign's trials run: a Dask ``LocalCluster`` it starts, or an existing Dask cluster.

* Local (default): ``--workers N`` worker processes, one thread each, the scheduler in this
  process; scheduler, workers and dashboard listen on 127.0.0.1 only.
* ``--scheduler tcp://HOST:PORT``: a cluster started with ``dask scheduler`` / ``dask worker``
  (or any deployment, e.g. dask-jobqueue). Its ports are the cluster's business.

Before any trial is submitted every worker is probed (:mod:`campaign_probe`): a worker
that cannot import the project, or that runs other sources or other numpy / CasADi / Python
versions than this process, is named and the campaign refused. A scheduler that does not
answer within ``connect_timeout_s``, or that has no worker within it, is an error too.

A worker that dies mid-trial (killed, out of memory) loses its trial to the scheduler, which
gives it to another worker; after ``allowed_failures`` deaths with the same trial the trial is
reported as failed (``KilledWorker``) instead of being retried for ever.
"""
from __future__ import annotations

import contextlib
import importlib.util
import logging
import signal
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from mavts_plant.study import campaign_worker

DEFAULT_CONNECT_TIMEOUT_S = 30.0
DEFAULT_ALLOWED_FAILURES = 2
LOOPBACK = "127.0.0.1"
_COMPARED = ("python", "numpy", "casadi", "mavts_sources")


class ClusterError(RuntimeError):
    """The cluster cannot run this campaign (unreachable, no workers, a worker without the environment)."""


@dataclass(frozen=True)
class ClusterOptions:
    """How to reach the workers.

    Attributes
    ----------
    scheduler : address of an existing scheduler (``tcp://HOST:PORT``); None starts a LocalCluster.
    workers : number of local worker processes (ignored with ``scheduler``).
    connect_timeout_s : bound on reaching the scheduler and on its first worker [s].
    allowed_failures : worker deaths a trial may cause before it is reported failed (LocalCluster;
        an existing scheduler uses its own ``distributed.scheduler.allowed-failures``).
    """

    scheduler: str | None = None
    workers: int = 2
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
    allowed_failures: int = DEFAULT_ALLOWED_FAILURES

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"--workers = {self.workers} must be >= 1")
        if not self.connect_timeout_s > 0.0:
            raise ValueError(f"--connect-timeout = {self.connect_timeout_s} must be > 0 s")
        if self.scheduler is not None and "://" not in self.scheduler:
            raise ValueError(f"--scheduler {self.scheduler!r} must be an address like tcp://HOST:PORT")


def dashboard_available() -> bool:
    """Dask's dashboard pages need bokeh (not a project requirement; the scheduler's HTTP server runs without)."""
    return importlib.util.find_spec("bokeh") is not None


@contextlib.contextmanager
def open_client(options: ClusterOptions) -> Iterator[Any]:
    """A connected ``distributed.Client`` with at least one worker; the LocalCluster is closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    with dask.config.set({"distributed.scheduler.allowed-failures": options.allowed_failures,
                          "distributed.comm.timeouts.connect": f"{options.connect_timeout_s}s"}):
        if options.scheduler is None:
            # The scheduler's HTTP server (dashboard, health) listens even without bokeh: a free
            # port on loopback, so campaigns side by side do not collide on 8787.
            # Ctrl-C reaches every process of the terminal's group: the worker processes ignore it
            # (an ignored signal stays ignored in a spawned child) and this process stops them.
            sigint = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                cluster = LocalCluster(n_workers=options.workers, threads_per_worker=1, processes=True,
                                       host=LOOPBACK, dashboard_address=f"{LOOPBACK}:0", silence_logs=logging.ERROR)
            except (OSError, RuntimeError, TimeoutError) as exc:
                raise ClusterError(f"the local cluster of {options.workers} workers did not start: "
                                   f"{type(exc).__name__}: {exc}") from None
            finally:
                signal.signal(signal.SIGINT, sigint)
            client = Client(cluster, timeout=options.connect_timeout_s)
        else:
            try:
                client = Client(options.scheduler, timeout=options.connect_timeout_s)
            except OSError as exc:
                raise ClusterError(f"scheduler {options.scheduler} not reachable within "
                                   f"{options.connect_timeout_s:g} s ({exc})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=options.connect_timeout_s)
        except TimeoutError:
            raise ClusterError(f"no worker joined the scheduler {client.scheduler.address} within "
                               f"{options.connect_timeout_s:g} s") from None
        yield client
    finally:
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)


def dashboard_link(client: Any) -> str | None:
    """The address of the scheduler's HTTP server (the dashboard, where bokeh is installed), if it runs one."""
    services = (client.scheduler_info() or {}).get("services", {})
    return client.dashboard_link if "dashboard" in services else None


def check_workers(client: Any, timeout_s: float) -> dict[str, dict[str, str]]:
    """Probe every worker; ClusterError naming each that lacks the environment or differs from this process.

    The probe goes through ``Client.run`` (the function itself pickled by value), not as a task:
    a task message naming a module the worker cannot import kills the worker instead of failing.
    """
    import cloudpickle

    from mavts_plant.study import campaign_probe

    cloudpickle.register_pickle_by_value(campaign_probe)
    here = campaign_worker.probe()
    try:
        answers = client.sync(client._run, campaign_probe.probe, on_error="return", callback_timeout=timeout_s)
    except TimeoutError:
        raise ClusterError(f"the workers of {client.scheduler.address} did not all answer the probe within "
                           f"{timeout_s:g} s: {sorted(client.scheduler_info()['workers'])}") from None
    problems = []
    for worker, theirs in sorted(answers.items()):
        if isinstance(theirs, BaseException):
            problems.append(f"{worker}: the probe failed ({type(theirs).__name__}: {theirs})")
        elif "error" in theirs:
            problems.append(f"{worker} on {theirs.get('host')}: cannot run a trial ({theirs['error']}); start it "
                            f"in the project's environment (source scripts/activate)")
        else:
            diff = [f"{k} {theirs.get(k)} (here {here[k]})" for k in _COMPARED if theirs.get(k) != here[k]]
            if diff:
                problems.append(f"{worker} on {theirs.get('host')}: {', '.join(diff)}")
    if problems:
        raise ClusterError("worker(s) unfit for this campaign: " + "; ".join(problems))
    return answers


def busy_workers(client: Any) -> tuple[int, int]:
    """(workers processing a task, workers) as the scheduler sees them now."""
    processing = client.processing()
    return sum(1 for keys in processing.values() if keys), len(processing)


def run_tasks(client: Any, tasks: list[campaign_worker.TrialTask],
              on_result: Callable[[campaign_worker.TrialTask, dict[str, Any]], None]) -> None:
    """Submit every task and hand each result to ``on_result`` as it arrives (in completion order).

    A trial whose workers kept dying comes back as a failed trial (``KilledWorker``); any other
    exception from the cluster (not from the trial, which reports its own) ends the campaign.
    KeyboardInterrupt cancels what is not finished and propagates.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    run = uuid.uuid4().hex[:8]
    futures = {client.submit(campaign_worker.run_trial, t, pure=False, key=f"mavts-trial-{t.trial_id}-{run}"): t
               for t in tasks}
    try:
        for future in as_completed(list(futures)):
            task = futures[future]
            if future.status == "finished":
                result = future.result()
            else:
                exc = future.exception()
                if not isinstance(exc, KilledWorker):
                    raise ClusterError(f"trial {task.trial_id}: the cluster failed it: {type(exc).__name__}: {exc}")
                result = {"trial_id": task.trial_id, "worker": None, "worker_host": None, "elapsed_s": None,
                          "metrics": {"seed": task.seed, "actuator_time_constant_s": task.actuator_time_constant_s,
                                      "controller": task.controller, "stable": False,
                                      "constraints_fulfilled": False, "error": f"KilledWorker: {exc}"}}
            future.release()
            on_result(task, result)
    finally:
        pending = [f for f in futures if f.status == "pending"]
        if pending:
            client.cancel(pending)


class Throttle:
    """Call ``fn`` at most every ``period_s``; the last value between calls."""

    def __init__(self, fn: Callable[[], Any], period_s: float) -> None:
        self._fn, self._period_s = fn, period_s
        self._last_t, self._value = -float("inf"), None

    def __call__(self) -> Any:
        now = time.monotonic()
        if now - self._last_t >= self._period_s:
            self._value, self._last_t = self._fn(), now
        return self._value
