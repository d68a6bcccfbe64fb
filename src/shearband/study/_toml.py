"""A TOML writer for case tables (the standard library reads TOML but does not write it).

Case data is tables of scalars and lists, with at most nested tables (``[solver.options]``);
that is all this emits. Strings are TOML basic strings with every character outside printable
ASCII escaped (``\\uXXXX``, or ``\\UXXXXXXXX`` beyond the BMP: JSON's surrogate pairs are not
TOML); floats through ``repr`` (round-trips exactly), with nan/inf spelled the TOML way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["dumps_toml"]


def _string(text: str) -> str:
    out = []
    for c in text:
        code = ord(c)
        if c in '"\\':
            out.append("\\" + c)
        elif 0x20 <= code < 0x7F:
            out.append(c)
        else:
            out.append(f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}")
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_string(str(k))} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def dumps_toml(data: Mapping[str, Any]) -> str:
    """``data``: a mapping of table name -> mapping of key -> value (nested mappings inline)."""
    lines: list[str] = []
    # Top-level scalars first: after a [table] header they would belong to that table.
    for name, table in data.items():
        if not isinstance(table, Mapping):
            lines.append(f"{_string(str(name))} = {_value(table)}")
    for name, table in data.items():
        if isinstance(table, Mapping):
            lines.append(f"[{name}]")
            lines.extend(f"{_string(str(k))} = {_value(v)}" for k, v in table.items())
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"
