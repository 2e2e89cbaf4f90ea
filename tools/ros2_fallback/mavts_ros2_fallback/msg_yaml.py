"""Message types by name, messages to YAML text, YAML values into messages.

These stand in for the parts of ``rosidl_runtime_py`` (not shipped as a wheel)
that ``ros2 topic echo|pub`` use. They work on any generated Python message
class (std_msgs, geometry_msgs, mavts_msgs, ...) through the introspection
every rosidl-generated class carries: ``get_fields_and_field_types()`` and
``SLOT_TYPES`` (rosidl_parser definitions, one per field, same order).

Echo output follows ros2cli: a block-style YAML mapping per message, nested
messages indented, sequences as ``- `` items, floats as PyYAML writes them
(``repr`` based), strings and sequences truncated at ``truncate_length``.
"""
from __future__ import annotations

import array
import importlib
import sys
from collections.abc import Callable
from typing import Any

import yaml

DEFAULT_TRUNCATE_LENGTH = 128
TRUNCATION_MARK = "..."
INTERFACE_KINDS = ("msg", "srv", "action")

# Inclusive value ranges of the ROS integer primitives, to name the bound in errors.
INTEGER_RANGES: dict[str, tuple[int, int]] = {
    "int8": (-(2**7), 2**7 - 1), "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1), "uint64": (0, 2**64 - 1),
    "char": (0, 2**8 - 1), "octet": (0, 2**8 - 1),
}
FLOAT_TYPENAMES = frozenset({"float", "double", "long double"})


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Name`` or ``pkg/Name`` (a message) -> (pkg, kind, Name).

    Raises
    ------
    ValueError
        When ``type_name`` has not 2 or 3 non-empty ``/``-separated parts or
        the kind is not one of msg, srv, action.
    """
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] not in INTERFACE_KINDS:
        raise ValueError(f"type name {type_name!r} is not 'pkg/msg/Name' or 'pkg/Name' "
                         f"(kind must be one of {', '.join(INTERFACE_KINDS)})")
    return parts[0], parts[1], parts[2]


def import_type(type_name: str) -> type:
    """The generated Python class of ``type_name`` (``pkg/msg/Name``, ``pkg/Name``).

    Raises
    ------
    ValueError
        When the name is malformed or no installed package provides the type
        (the message says which module was tried).
    """
    package, kind, name = split_type_name(type_name)
    module_name = f"{package}.{kind}"
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"The passed message type is invalid: {type_name!r} "
                         f"(cannot import {module_name}: {exc})") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ValueError(f"The passed message type is invalid: {type_name!r} "
                         f"({module_name} has no {name})")
    return cls


def canonical_type_name(cls: type) -> str:
    """``pkg/msg/Name`` of a generated class (its module is ``pkg.msg._name``)."""
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


def is_message(value: Any) -> bool:
    """True for an instance of a rosidl-generated message class."""
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "SLOT_TYPES")


# ---------------------------------------------------------------- to YAML
def message_to_dict(msg: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
                    no_arr: bool = False, no_str: bool = False) -> dict[str, Any]:
    """Plain ordered dict of a message (nested messages as dicts, arrays as lists)."""
    return {field: to_plain(getattr(msg, field), truncate_length, no_arr, no_str)
            for field in msg.get_fields_and_field_types()}


def to_plain(value: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
             no_arr: bool = False, no_str: bool = False) -> Any:
    """Plain Python value (dict, list, str, number) of a field value or message."""
    if is_message(value):
        return message_to_dict(value, truncate_length, no_arr, no_str)
    if isinstance(value, bytes):
        # A single `byte` field is a 1-byte bytes object; show it as text like ros2cli.
        value = "".join(chr(c) for c in value)
    if isinstance(value, str):
        if no_str:
            return f"<string length: {len(value)}>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + TRUNCATION_MARK
        return value
    if hasattr(value, "tolist") and type(value) not in (int, float, bool):
        value = value.tolist()  # numpy arrays (fixed-size fields) and numpy scalars
    if isinstance(value, array.array):
        value = value.tolist()  # unbounded numeric sequences
    if isinstance(value, (list, tuple)):
        if no_arr and value:
            return f"<sequence length: {len(value)}>"
        items = list(value)
        truncated = truncate_length is not None and len(items) > truncate_length
        if truncated:
            items = items[:truncate_length]
        out = [to_plain(v, truncate_length, no_arr, no_str) for v in items]
        return out + [TRUNCATION_MARK] if truncated else out
    return value


def to_yaml(value: Any, flow_style: bool = False) -> str:
    """YAML text of a plain value (dict, list or scalar), ros2cli style.

    A bare scalar is written without PyYAML's ``...`` document-end line.
    """
    text = yaml.safe_dump(value, allow_unicode=True, width=sys.maxsize,
                          default_flow_style=flow_style, sort_keys=False)
    if not isinstance(value, (dict, list)) and text.endswith("\n...\n"):
        text = text[: -len("...\n")]
    return text


def message_to_yaml(msg: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
                    no_arr: bool = False, no_str: bool = False,
                    flow_style: bool = False) -> str:
    """YAML text of a message (ends with a newline)."""
    return to_yaml(message_to_dict(msg, truncate_length, no_arr, no_str), flow_style)


def select_field(msg: Any, field_path: str) -> Any:
    """Value of a dotted field path (``header.stamp``) of a message.

    Raises
    ------
    ValueError
        Naming the first path element the message does not have.
    """
    value = msg
    for name in (p for p in field_path.split(".") if p):
        if not is_message(value) or name not in value.get_fields_and_field_types():
            raise ValueError(f"Invalid field {field_path!r}: {name!r} is not a field of "
                             f"{type(value).__name__}")
        value = getattr(value, name)
    return value


# ---------------------------------------------------------------- from YAML
def parse_values(text: str) -> dict[str, Any]:
    """YAML text of ``ros2 topic pub`` values (``'{data: 1.0}'``) -> mapping.

    Raises
    ------
    ValueError
        When the text is not YAML or not a mapping (empty text is ``{}``).
    """
    try:
        values = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as exc:
        raise ValueError(f"values are not valid YAML: {exc}") from None
    if values is None:
        return {}
    if not isinstance(values, dict):
        raise ValueError(f"values must be a YAML mapping like '{{field: value}}', got {text!r}")
    return values


def fill_message(msg: Any, values: dict[str, Any],
                 now: Callable[[], Any] | None = None, _path: str = "") -> Any:
    """Set the fields of ``msg`` from a nested mapping; returns ``msg``.

    ``now`` returns a ``builtin_interfaces/msg/Time``; with it a Time field
    given as ``now`` and a ``std_msgs/msg/Header`` given as ``auto`` get the
    current time, as in ros2cli.

    Raises
    ------
    ValueError
        Naming the dotted field, the value and the expected type or bound.
    """
    if not isinstance(values, dict):
        raise ValueError(f"field '{_path.rstrip('.') or '<message>'}': expected a mapping for "
                         f"{type(msg).__name__}, got {values!r}")
    fields = list(msg.get_fields_and_field_types())
    slot_types = dict(zip(fields, msg.SLOT_TYPES))
    for name, value in values.items():
        path = f"{_path}{name}"
        if name not in slot_types:
            raise ValueError(f"field '{path}' is not a field of {type(msg).__name__} "
                             f"(fields: {', '.join(fields)})")
        coerced = _coerce(getattr(msg, name), slot_types[name], value, path, now)
        try:
            setattr(msg, name, coerced)
        except (AssertionError, TypeError, ValueError) as exc:
            raise ValueError(f"field '{path}': value {value!r} rejected by "
                             f"{type(msg).__name__}: {exc}") from None
    return msg


def _coerce(current: Any, slot_type: Any, value: Any, path: str,
            now: Callable[[], Any] | None) -> Any:
    if hasattr(slot_type, "value_type"):  # Array, BoundedSequence, UnboundedSequence
        if not isinstance(value, list):
            raise ValueError(f"field '{path}': expected a list, got {value!r}")
        element_class = _namespaced_class(slot_type.value_type)
        return [_coerce(element_class() if element_class else None, slot_type.value_type,
                        v, f"{path}[{i}]", now) for i, v in enumerate(value)]
    if hasattr(slot_type, "namespaces"):  # a nested message
        msg = current if current is not None else _namespaced_class(slot_type)()
        full = "/".join([*slot_type.namespaces, slot_type.name])
        if now is not None and full == "builtin_interfaces/msg/Time" and value == "now":
            return now()
        if now is not None and full == "std_msgs/msg/Header" and value == "auto":
            msg.stamp = now()
            return msg
        return fill_message(type(msg)(), value, now, f"{path}.")
    typename = getattr(slot_type, "typename", None)
    if typename is None:  # string / wstring
        if isinstance(value, (dict, list)) or value is None:
            raise ValueError(f"field '{path}': expected a string, got {value!r}")
        return value if isinstance(value, str) else str(value)
    return _coerce_basic(typename, value, path)


def _coerce_basic(typename: str, value: Any, path: str) -> Any:
    if typename == "boolean":
        if not isinstance(value, bool):
            raise ValueError(f"field '{path}': expected true/false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if typename == "byte" and isinstance(value, (bytes, str)) and len(value) == 1:
            return value.encode("latin-1") if isinstance(value, str) else value
        raise ValueError(f"field '{path}': expected a number ({typename}), got {value!r}")
    if typename in FLOAT_TYPENAMES:
        return float(value)
    if typename == "byte":
        lo, hi = INTEGER_RANGES["uint8"]
    else:
        lo, hi = INTEGER_RANGES[typename]
    if float(value) != int(value):
        raise ValueError(f"field '{path}': {typename} needs an integer, got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"field '{path}': {value!r} outside the {typename} range [{lo}, {hi}]")
    return bytes([int(value)]) if typename == "byte" else int(value)


def _namespaced_class(slot_type: Any) -> type | None:
    if not hasattr(slot_type, "namespaces"):
        return None
    module = importlib.import_module(".".join(slot_type.namespaces))
    return getattr(module, slot_type.name)
