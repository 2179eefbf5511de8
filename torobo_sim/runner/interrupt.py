"""Turn SIGINT/SIGTERM into a flag checked between steps, so a run ends cleanly and its log
is finished with every completed step."""

from __future__ import annotations

import signal
import threading


class StopFlag:
    """Context manager: while active, SIGINT and SIGTERM set ``.stopped`` instead of killing."""

    def __init__(self):
        self.stopped = False
        self.signal_name = None
        self._previous = {}

    def _handle(self, signum, _frame):
        self.stopped = True
        self.signal_name = signal.Signals(signum).name

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False
