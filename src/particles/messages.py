"""How a path or any other outside text appears in a message: printable and bounded.

A file name may hold any byte but ``/`` and NUL: an escape sequence that would recolour
or clear a terminal, a newline that would split a one-paragraph message, a carriage
return that would overwrite it. Every message shows outside text through
:func:`printable` (paths through :func:`shown`, which also shortens long ones), and the
command line passes each whole message through it once more before printing, so that no
control character reaches a terminal from any message. Standard library only: the
command line imports it before anything else.
"""

from __future__ import annotations

import re

#: The longest path or value quoted whole in a message; longer ones are shortened.
SHOWN_CHARS = 160

#: C0 controls (newline and tab included), DEL and the C1 controls (U+0080 - U+009F,
#: which some terminals take as escape sequences too), and the Unicode line and
#: paragraph separators.
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029]")
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(match: re.Match[str]) -> str:
    char = match.group()
    named = _NAMED.get(char)
    if named is not None:
        return named
    code = ord(char)
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def printable(text: object) -> str:
    """``text`` with every control character written as an escape (``\\n``, ``\\x1b``),
    as Python writes it in a string literal; printable text is unchanged."""
    return _CONTROL.sub(_escape, str(text))


def shown(value: object) -> str:
    """``value`` (a path) for a message: printable (:func:`printable`), whole, or its
    start and end around "..." past :data:`SHOWN_CHARS` characters."""
    text = printable(value)
    if len(text) <= SHOWN_CHARS:
        return text
    half = (SHOWN_CHARS - 3) // 2
    return f"{text[:half]}...{text[-half:]}"


__all__ = ["SHOWN_CHARS", "printable", "shown"]
