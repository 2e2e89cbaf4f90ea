"""The status line of ``scripts/mavts hil`` on stderr: progress (silenced by --quiet) and failures (never)."""
from __future__ import annotations

import sys
import time

NON_TTY_PROGRESS_PERIOD_S = 5.0


class Progress:
    """One status line: the operator's latest ``status:`` log line (\\r-updated on a terminal)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last_print_s = 0.0
        self._last = ""

    def show(self, text: str) -> None:
        if not self.enabled or not text:
            return
        if self.tty:
            sys.stderr.write("\r" + text[:150].ljust(150))
            sys.stderr.flush()
        elif text != self._last and time.monotonic() - self._last_print_s >= NON_TTY_PROGRESS_PERIOD_S:
            sys.stderr.write(text + "\n")
            self._last_print_s = time.monotonic()
        self._last = text

    def say(self, text: str) -> None:
        if self.enabled:
            sys.stderr.write(("\n" if self.tty and self._last else "") + f"[hil] {text}\n")
            self._last = ""

    def fail(self, text: str) -> None:
        """Why a run failed: a result, so said even with --quiet (a caller that silenced progress still needs it)."""
        sys.stderr.write(("\n" if self.enabled and self.tty and self._last else "") + f"[hil] {text}\n")
        self._last = ""
