"""Lines laid out in advance, each a few runs of text in one style, drawn straight to rich
segments: no wrapping, no span bookkeeping. The map and the compact grid are hundreds of
one-character cells, and a :class:`rich.text.Text` of them costs several milliseconds a
frame to wrap and divide; these cost a fraction of that.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from itertools import groupby

from rich.console import Console, ConsoleOptions
from rich.measure import Measurement
from rich.segment import Segment
from rich.style import Style

Run = tuple[str, str]  # (text, style), the style as rich parses it ("" for none)


class StyledLines:
    """Lines of runs; a line wider than the space it is given is cropped by its container."""

    def __init__(self, lines: Sequence[Sequence[Run]]) -> None:
        self.lines = [list(line) for line in lines]

    @classmethod
    def from_cells(cls, rows: Iterable[Iterable[Run]]) -> StyledLines:
        """Rows of one-cell runs, neighbours of one style merged into one run."""
        return cls([[("".join(text for text, _ in run), style)
                     for style, run in groupby(row, key=lambda cell: cell[1])] for row in rows])

    @property
    def plain(self) -> str:
        """The text without styles, lines joined by newlines."""
        return "\n".join("".join(text for text, _ in line) for line in self.lines)

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> Iterator[Segment]:
        for line in self.lines:
            for text, style in line:
                yield Segment(text, Style.parse(style) if style else None)
            yield Segment.line()

    def __rich_measure__(self, console: Console, options: ConsoleOptions) -> Measurement:
        width = max((sum(len(text) for text, _ in line) for line in self.lines), default=0)
        return Measurement(width, width)
