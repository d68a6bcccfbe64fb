"""The key-checking helpers every section of a case file (and a sweep file) shares.

Each check raises a :class:`~shearband.errors.CaseFileError` whose one-line message is
``"SOURCE: dotted.key: VALUE: expected WHAT"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import CaseFileError, did_you_mean

__all__ = ["MAX_DEPTH", "Keys", "show"]

#: Deepest nesting of tables and arrays a case or sweep accepts ([solver] options is depth 3).
MAX_DEPTH = 16


class Keys:
    """Typed getters and error builders for the tables of the input named ``source``."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str) -> CaseFileError:
        # A key is any TOML string: quote one with a newline or other unprintable characters, so
        # that the message stays one line.
        shown = key if key.isprintable() else repr(key)
        return CaseFileError(f"{self.source}: {shown}: {message}", file=self.source, key=key)

    def bad(self, key: str, value: Any, expected: str) -> CaseFileError:
        return self.fail(key, f"{show(value)}: expected {expected}")

    def table(self, data: Mapping[str, Any], name: str, required: bool) -> dict[str, Any]:
        value = data.get(name)
        if value is None:
            if required:
                raise self.fail(name, "missing table [" + name + "]")
            return {}
        if not isinstance(value, dict):
            raise self.bad(name, value, f"a table [{name}]")
        return value

    def check_keys(self, section: str, table: Mapping[str, Any], allowed: tuple[str, ...], what: str) -> None:
        for key in table:
            if key not in allowed:
                raise self.fail(
                    f"{section}.{key}",
                    f"unknown key{did_you_mean(key, allowed)}; {what} takes: {', '.join(allowed)}",
                )

    def number(self, section: str, table: Mapping[str, Any], key: str, expected: str,
               ok: Callable[[float], bool], default: float | None = None) -> float:
        dotted = f"{section}.{key}"
        if key not in table:
            if default is not None:
                return default
            raise self.fail(dotted, f"missing; expected {expected}")
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.bad(dotted, value, expected)
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            raise self.bad(dotted, value, expected) from None
        if not (math.isfinite(number) and ok(number)):
            raise self.bad(dotted, number, expected)
        return number

    def integer(self, section: str, table: Mapping[str, Any], key: str, least: int, default: int) -> int:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise self.bad(f"{section}.{key}", value, f"an integer >= {least}")
        return value

    def choice(self, section: str, table: Mapping[str, Any], key: str, choices: tuple[str, ...],
               default: str | None = None) -> str:
        dotted = f"{section}.{key}"
        if key not in table:
            if default is not None:
                return default
            raise self.fail(dotted, f"missing; expected one of: {', '.join(choices)}")
        value = table[key]
        if not isinstance(value, str) or value not in choices:
            hint = did_you_mean(value, choices) if isinstance(value, str) else ""
            raise self.bad(dotted, value, f"one of: {', '.join(choices)}{hint}")
        return value

    def check_depth(self, data: Mapping[str, Any]) -> None:
        """Refuse tables and arrays nested deeper than :data:`MAX_DEPTH` (before any recursion:
        copying or printing a 5000-deep array would exceed Python's recursion limit)."""
        stack: list[tuple[str, Any, int]] = [(str(k), v, 1) for k, v in data.items()]
        while stack:
            key, value, depth = stack.pop()
            if depth > MAX_DEPTH:
                raise self.fail(key, f"nested more than {MAX_DEPTH} levels deep; expected a "
                                "number, a string, a list of them or a table of them")
            if isinstance(value, Mapping):
                stack.extend((f"{key}.{k}", v, depth + 1) for k, v in value.items())
            elif isinstance(value, list | tuple):
                stack.extend((key, v, depth + 1) for v in value)


def show(value: Any) -> str:
    """``repr(value)`` cut to 60 characters; integers too long to print are shown by size."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        digits = str(len(str(abs(value)))) if value.bit_length() < 14000 else "over 4000"
        return f"an integer of {digits} digits"
    try:
        text = repr(value)
    except ValueError:  # a nested integer beyond Python's int-to-str limit
        text = f"<{type(value).__name__}>"
    return text if len(text) <= 60 else text[:57] + "..."
