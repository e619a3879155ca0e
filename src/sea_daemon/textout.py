"""The CLI's output: rich on a terminal, plain lines to a pipe, rich imported only when needed.

Scripted experiments call the CLI in loops with its output piped; importing rich (its markup
parser alone is 35 ms here) was a fifth of a client command's wall time. To a pipe, text goes
out as `print` would write it, the console markup removed exactly as rich parses it (a tag is
`[` then a-z, `#`, `/` or `@`; a backslash escapes it), and never wrapped at 80 columns.
"""

from __future__ import annotations

import re
import sys
from typing import IO, Any

__all__ = ["LazyConsole", "plain_text"]

#: rich.markup's tag pattern: optional backslashes, then [tag].
_TAG = re.compile(r"(\\*)\[([a-z#/@][^\[]*?)\]")


def plain_text(markup: str) -> str:
    """`markup` without its console tags, as rich would print it to a pipe."""

    def replace(m: re.Match[str]) -> str:
        backslashes, escaped = divmod(len(m.group(1)), 2)
        literal = "\\" * backslashes
        return literal + ("[" + m.group(2) + "]" if escaped else "")

    return _TAG.sub(replace, markup)


class LazyConsole:
    """`print` like rich's Console; rich itself is imported on a terminal or for a renderable
    (a table, a progress bar) only."""

    def __init__(self, stderr: bool = False) -> None:
        self._stderr = stderr
        self._rich: Any = None

    @property
    def stream(self) -> IO[str]:
        """Where this console writes (looked up each time: tests swap sys.stdout)."""
        return sys.stderr if self._stderr else sys.stdout

    @property
    def is_terminal(self) -> bool:
        """Whether the stream is a terminal."""
        isatty = getattr(self.stream, "isatty", None)
        return bool(isatty and isatty())

    @property
    def rich(self) -> Any:
        """The rich Console behind this one, made on first use."""
        if self._rich is None:
            from rich.console import Console

            self._rich = Console(stderr=self._stderr)
        return self._rich

    def print(self, *objects: Any, **options: Any) -> None:
        """Print plain text to a pipe, anything else (or to a terminal) through rich."""
        if not self.is_terminal and all(isinstance(o, str) for o in objects):
            print(*(plain_text(o) for o in objects), file=self.stream, flush=True)
            return
        self.rich.print(*objects, **options)
