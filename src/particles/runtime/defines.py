"""``-D`` defines: the structure a program is specialised for (never a number to animate)."""

from __future__ import annotations

from collections.abc import Mapping

Define = str | int | float | bool | None


def format_define(name: str, value: Define) -> str:
    """``-D NAME`` for flags, ``-D NAME=value`` otherwise (floats keep full precision)."""
    if value is None or value is True:
        return f"-D{name}"
    if isinstance(value, float):
        return f"-D{name}={float(value)!r}"
    return f"-D{name}={value}"


def define_flags(defines: Mapping[str, Define]) -> list[str]:
    """The compiler options for ``defines``, sorted; ``False`` means absent."""
    return [format_define(k, v) for k, v in sorted(defines.items()) if v is not False]
