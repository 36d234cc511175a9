"""The one error root: ``HilgaitError`` for everything hilgait raises on purpose, ``UserError`` for what a user can fix.

``cli.main`` catches ``UserError`` only and prints it as one line (exit 2);
anything else, a ``ValueError`` from a bug included, shows its traceback, so a
bug never poses as a user mistake.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class HilgaitError(Exception):
    """Base of hilgait's own errors."""


class UserError(HilgaitError):
    """A problem the user can fix (bad input, a missing file, a busy port): the message names it, ``hint`` says what to do."""

    def __init__(self, message: str, hint: str = "") -> None:
        super().__init__(message)
        self.message, self.hint = message, hint

    def __str__(self) -> str:
        return f"{self.message}; {self.hint}" if self.hint else self.message


def did_you_mean(key: str, names: Iterable[str]) -> str:
    """' (did you mean 'pop'?)' for a typo'd key: a known name it abbreviates or extends (population -> pop), else the nearest
    spelling; '' when nothing is close."""
    known = sorted(set(names))
    stems = sorted((n for n in known if key.startswith(n) or n.startswith(key)), key=len, reverse=True)
    close = stems[:1] or difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
