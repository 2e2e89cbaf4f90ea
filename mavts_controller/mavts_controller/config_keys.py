"""Unknown keys in a configuration file (airframe, scenario): refused, with the path and the nearest name.

A typo such as ``tolerances: {positon_m: 0.1}`` must not run with the default
it meant to replace, so every level of a file is checked against the keys its
loader reads. The error names the whole dotted path of the key and, when one
is close, the valid name it most likely meant.
"""
from __future__ import annotations

import difflib
from typing import Any, Iterable, Mapping

CLOSE_ENOUGH = 0.6
"""difflib ratio from which a known key is offered as "did you mean" (0.6: one or two letters off)."""


def check_known_keys(data: Mapping[str, Any], known: Iterable[str], where: str, path: str = "") -> None:
    """Raise ValueError naming the first key of ``data`` not in ``known``.

    ``where`` names the file (``scenario paper``), ``path`` the level inside it
    (``tolerances``; empty at the top).
    """
    known = sorted(known)
    for key in data:
        if key in known:
            continue
        dotted = f"{path}.{key}" if path else str(key)
        close = difflib.get_close_matches(str(key), known, n=1, cutoff=CLOSE_ENOUGH)
        hint = f"; did you mean '{f'{path}.' if path else ''}{close[0]}'?" if close else ""
        raise ValueError(f"{where}: unknown key '{dotted}'{hint} (known{f' in {path}' if path else ''}: "
                         f"{', '.join(known)})")


def check_schema(data: Any, schema: Mapping[str, Any], where: str, path: str = "") -> None:
    """:func:`check_known_keys` at every level ``schema`` describes.

    ``schema`` maps each known key to None (a value), to a nested schema (a
    mapping), or to a one-element list holding the schema of each list item.
    Values of the wrong type are left to the loader's own checks, which name them.
    """
    if not isinstance(data, Mapping):
        return
    check_known_keys(data, schema, where, path)
    for key, sub in schema.items():
        if key not in data or sub is None:
            continue
        child = f"{path}.{key}" if path else key
        if isinstance(sub, list) and isinstance(data[key], list):
            for index, item in enumerate(data[key]):
                check_schema(item, sub[0], where, f"{child}[{index}]")
        elif isinstance(sub, Mapping):
            check_schema(data[key], sub, where, child)
