"""The campaign's progress bar on stderr (tqdm): trials done, failed, unstable, workers busy, ETA."""
from __future__ import annotations

import sys
from typing import Any, Callable


class Progress:
    """One bar over every phase of a campaign (a ``--sweep`` T_a adds its trials when it starts).

    ``failed`` counts trials that ended in an error (a crash, a worker killed too often);
    ``unstable`` those that ran and did not end stable.
    """

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet
        self.failed = self.unstable = 0
        self._busy: Callable[[], tuple[int, int] | None] = lambda: None
        self._bar: Any = None

    def attach(self, client: Any, busy: Callable[[], tuple[int, int] | None]) -> None:
        """Say where the trials run (and the dashboard, when one is served); start the bar."""
        from mavts_plant.study.campaign_cluster import dashboard_available, dashboard_link

        self._busy = busy
        if self.quiet:
            return
        link = dashboard_link(client)
        if link is None:
            dashboard = "no dashboard (the scheduler serves none)"
        else:
            note = "" if dashboard_available() else " (its pages need bokeh, not installed here)"
            dashboard = f"dashboard {link}{note}"
        workers = len(client.scheduler_info()["workers"])
        print(f"mavts campaign: scheduler {client.scheduler.address}, {workers} workers, {dashboard}",
              file=sys.stderr, flush=True)

    def plan(self, trials: int, already_done: list[dict[str, Any]]) -> None:
        """Add ``trials`` to the bar; ``already_done``: the metrics of those an earlier run finished."""
        for metrics in already_done:
            self._count(metrics)
        if self.quiet:
            return
        if self._bar is None:
            from tqdm import tqdm
            self._bar = tqdm(total=0, unit="trial", file=sys.stderr, dynamic_ncols=True, desc="campaign")
        self._bar.total += trials
        self._bar.update(len(already_done))
        self._postfix()

    def _count(self, metrics: dict[str, Any]) -> None:
        if "error" in metrics:
            self.failed += 1
        elif not metrics.get("stable"):
            self.unstable += 1

    def update(self, metrics: dict[str, Any]) -> None:
        """One more trial finished with these metrics."""
        self._count(metrics)
        if self._bar is not None:
            self._bar.update(1)
            self._postfix()

    def _postfix(self) -> None:
        busy = self._busy()
        fields = {"failed": self.failed, "unstable": self.unstable}
        if busy is not None:
            fields["busy"] = f"{busy[0]}/{busy[1]}"
        self._bar.set_postfix(fields, refresh=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
