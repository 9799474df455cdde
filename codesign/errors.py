"""The error a task file, a catalog or a design file raises, and how its lines are printed.

Every message may echo what the user wrote, so each line is made safe for a
terminal here, once, for every error path: control characters (a newline, an
ANSI escape, a bidirectional override) are shown escaped, and a line is cut to
a length a terminal can show.
"""

from __future__ import annotations

import unicodedata

__all__ = ["SpecError", "SpecErrors", "no_value", "printable", "shown"]

#: Longest error line printed, in characters (an echoed value is cut, not the file name).
MAX_LINE = 400

#: Longest echo of a value inside a message.
MAX_ECHO = 60

_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def printable(text: str) -> str:
    """``text`` with every control, format or line-separator character escaped.

    Parameters
    ----------
    text : str

    Returns
    -------
    str
        One line that prints as itself: ``"a\\nb"`` for a newline, ``"\\x1b"``
        for an escape, ``"\\u202e"`` for a right-to-left override.
    """
    out = []
    for ch in str(text):
        # Cc: C0/C1 controls and DEL; Cf: bidi overrides, zero-width marks;
        # Zl/Zp: line and paragraph separators some terminals break lines at.
        if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp", "Cs"):
            code = ord(ch)
            out.append(_NAMED.get(ch) or (f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"))
        else:
            out.append(ch)
    return "".join(out)


def shown(raw: object, limit: int = MAX_ECHO) -> str:
    """How a value the user wrote is echoed in a message: as text, escaped, cut to ``limit``;
    a YAML boolean or null as the file spells it (``true``, ``false``, ``null``), not as Python does."""
    if isinstance(raw, bool) or raw is None:
        return {True: "true", False: "false", None: "null"}[raw]
    text = raw if isinstance(raw, str) else repr(raw)
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return printable(text)


def no_value(optional: bool) -> str:
    """The message for a key written without a value (``key:`` alone, ``~`` or ``null``), which YAML
    reads as null: refused rather than read as absent; deleting the line is offered only where the
    key may be left out."""
    return "no value (empty, ~ or null): give one" + (", or delete the key to leave it out" if optional else "")


class SpecError(ValueError):
    """A task file that cannot be used; ``errors`` holds ``(path, message)`` pairs.

    ``str(error)`` gives one line per problem, ``FILE: path: message``, each
    escaped by :func:`printable` so that no echoed input can break a line or
    reach the terminal as a control sequence.
    """

    def __init__(self, source: str, errors: list[tuple[str, str]]):
        self.source = source
        self.errors = list(errors)
        super().__init__("\n".join(self.lines()))

    def lines(self) -> list[str]:
        """The error lines, each ``FILE: path: message`` (or ``FILE: message``)."""
        out = []
        for path, message in self.errors:
            line = f"{self.source}: {path}: {message}" if path else f"{self.source}: {message}"
            line = printable(line)
            if len(line) > MAX_LINE:
                line = line[: MAX_LINE - 1] + "…"
            out.append(line)
        return out


class SpecErrors(SpecError):
    """The errors of several files at once (a task's two catalogs, say), each line naming its own file,
    so that one run shows every file's problems rather than the first file's alone."""

    def __init__(self, parts: list[SpecError]):
        self.parts = tuple(parts)
        self.source = self.parts[0].source
        self.errors = [e for part in self.parts for e in part.errors]
        ValueError.__init__(self, "\n".join(self.lines()))

    def lines(self) -> list[str]:
        return [line for part in self.parts for line in part.lines()]
