"""Turning Ctrl-C and SIGTERM into a request to stop at the next tick.

Raising KeyboardInterrupt in the middle of writing a log record could leave the file in a
state its footer cannot describe, so the first SIGINT or SIGTERM only sets
:attr:`StopRequest.signal`; the run loop checks it between ticks, ends the run and writes
what exists. A second one raises KeyboardInterrupt as usual (the user insists).
"""

from __future__ import annotations

import signal
import threading
from types import FrameType

EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + signal number


class StopRequest:
    """Context manager: while active, SIGINT/SIGTERM ask the run to stop."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signal is not None

    @property
    def exit_status(self) -> int:
        """The shell's status for the signal that stopped the run (0 when none did)."""
        return 0 if self.signal is None else EXIT_STATUS.get(self.signal, 128 + self.signal)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for signum in EXIT_STATUS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
