"""Single key presses on a terminal (``q`` leaves ``swarm watch``), without blocking.

:class:`KeyReader` puts the terminal in cbreak mode (keys arrive one by one, unechoed,
Ctrl-C still a signal) for as long as it is active and restores it after; :meth:`read`
returns the keys pressed since the last call. Off a terminal it reads nothing.
"""

from __future__ import annotations

import os
import select
import sys


class KeyReader:
    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self.enabled = enabled
        self._saved = None

    def __enter__(self) -> KeyReader:
        if not self.enabled:
            return self
        try:
            import termios
            import tty

            fd = self.stream.fileno()
            if not os.isatty(fd):
                self.enabled = False
                return self
            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        except (ImportError, OSError, ValueError, AttributeError):
            self.enabled = False
        return self

    def read(self) -> str:
        if not self.enabled:
            return ""
        fd = self.stream.fileno()
        out = ""
        while select.select([fd], [], [], 0)[0]:
            chunk = os.read(fd, 64)
            if not chunk:
                break
            out += chunk.decode(errors="replace")
        return out

    def __exit__(self, *exc_info: object) -> None:
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None
