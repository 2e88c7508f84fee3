"""Message types: built from a file's embedded definitions, or the built-in ones.

A log carries the definitions of its types (MCAP schemas, ROS 1 connection
headers, ROS 2 bag ``message_definitions``). `typestore_from_definitions`
registers them in a fresh rosbags `Typestore`, so a file decodes with the
definitions it was written with; a type without a definition falls back to the
rosbags built-in one (ROS 1 Noetic, ROS 2 Humble). `build_message` makes a
message object from a flat ``{field path: value}`` mapping, with zeros and
empty sequences for everything not given.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from cfest.errors import LogFormatError

Path = tuple[str | int, ...]

_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4

_DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


@lru_cache(maxsize=2)
def builtin_typestore(ros1: bool) -> Typestore:
    """The rosbags built-in types: ROS 1 Noetic, or ROS 2 Humble. Do not register into it."""
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def typestore_from_definitions(
    definitions: Iterable[tuple[str, str, str]], *, ros1: bool, source: str
) -> Typestore:
    """A fresh typestore holding the given types.

    Args:
        definitions: (msgtype, format, text) with format ``msg`` or ``idl``; an
            empty text means "use the built-in definition of msgtype".
        ros1: Whether built-in fallbacks come from ROS 1 (else ROS 2).
        source: The file, for error messages.

    Raises:
        LogFormatError: A definition does not parse or contradicts another one.
    """
    store = get_typestore(Stores.EMPTY)
    for msgtype, fmt, text in definitions:
        if msgtype in store.fielddefs:
            continue
        try:
            if text.strip():
                if fmt == "idl":
                    types = get_types_from_idl(text)
                else:
                    types = get_types_from_msg(text, msgtype)
            elif msgtype in (builtin := builtin_typestore(ros1)).fielddefs:  # loaded only here
                types = _closure(builtin, msgtype)
            else:
                continue
            store.register(types)
        except Exception as err:  # rosbags raises several kinds on a bad definition
            raise LogFormatError(
                f"{source}: the definition of {msgtype} embedded in the file cannot be used: {err}"
            ) from err
    return store


def _closure(store: Typestore, msgtype: str) -> dict[str, Any]:
    """A type and every type it refers to, as a typesdict."""
    out: dict[str, Any] = {}
    todo: list[Any] = [msgtype]
    while todo:
        name = todo.pop()
        if name in out:
            continue
        out[name] = store.fielddefs[name]
        for _, (kind, spec) in store.fielddefs[name][1]:
            if kind == _NAME:
                todo.append(spec)
            elif kind in (_ARRAY, _SEQUENCE) and spec[0][0] == _NAME:
                todo.append(spec[0][1])
    return out


def build_message(
    store: Typestore, msgtype: str, values: Mapping[Path, Any], prefix: Path = ()
) -> Any:
    """A message object of `msgtype` with the given field values.

    Args:
        store: The typestore whose classes to use.
        msgtype: The type to build.
        values: Field path (``("header", "stamp", "sec")``) to value; a
            sequence of messages takes its length from the value at its own path.
        prefix: Path of this message inside the outer one.
    """
    kwargs = {
        name: _build_field(store, desc, (*prefix, name), values)
        for name, desc in store.fielddefs[msgtype][1]
    }
    return store.types[msgtype](**kwargs)


def _build_field(store: Typestore, desc: Any, path: Path, values: Mapping[Path, Any]) -> Any:
    kind, spec = desc
    if kind == _BASE:
        name = spec[0]
        if name == "string":
            return str(values.get(path, ""))
        value = values.get(path, 0)
        if name == "bool":
            return bool(value)
        return float(value) if name.startswith("float") else int(value)
    if kind == _NAME:
        return build_message(store, spec, values, path)
    sub, size = spec
    if sub[0] == _NAME:
        count = size if kind == _ARRAY else int(values.get(path, 0))
        return [build_message(store, sub[1], values, (*path, i)) for i in range(count)]
    if sub[1][0] == "string":
        return [str(v) for v in values.get(path, [""] * size if kind == _ARRAY else [])]
    dtype = _DTYPES[sub[1][0]]
    default = np.zeros(size, dtype=dtype) if kind == _ARRAY else np.zeros(0, dtype=dtype)
    return np.asarray(values.get(path, default), dtype=dtype)
