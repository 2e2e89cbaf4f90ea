"""The first call a campaign sends to every Dask worker: can it run a trial, and with what.

This module is sent to the workers by value (``cloudpickle.register_pickle_by_value``), so it
reaches a worker that cannot import the project too; there it reports the import error
instead of the worker dying on a message it cannot unpickle (which a trial would do).
"""
from __future__ import annotations


def probe() -> dict[str, str]:
    """:func:`mavts_plant.study.campaign_worker.probe` here, or ``{"error": ...}`` when it cannot be imported."""
    import importlib
    import platform

    try:
        worker_module = importlib.import_module("mavts_plant.study.campaign_worker")
        return worker_module.probe()
    except Exception as exc:  # noqa: BLE001 - whatever stops the import is what the user must hear
        return {"error": f"{type(exc).__name__}: {exc}", "host": platform.node()}
