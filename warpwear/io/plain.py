"""Plain JSON and TOML types from what warpwear's results hold (numpy scalars and arrays, tuples, sets,
dataclasses, paths, enums), written once for both formats (:func:`jsonable`, :func:`tomlable`): what
:func:`warpwear.io.files.write_json` and :func:`~warpwear.io.files.write_toml` write. Anything a format
cannot hold raises a :class:`TypeError` (or :class:`ValueError`) naming where it sits.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import enum
import json
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["jsonable", "tomlable"]


def _where(path: str) -> str:
    return f" at {path}" if path else ""


_GO_ON = object()  # a leaf converter's answer for an object that is not a leaf of its format


def _json_leaf(obj: Any, path: str) -> Any:
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (_dt.datetime, _dt.date, _dt.time)):
        return obj.isoformat()
    return _GO_ON


def _json_key(key: Any, path: str) -> tuple[str, Any]:
    """(the JSON key, what names it in a message)."""
    k = key.item() if isinstance(key, np.generic) else key
    if isinstance(k, enum.Enum):
        k = k.value
    if not isinstance(k, (str, int, float, bool)) and k is not None:
        raise TypeError(f"cannot use the key {key!r}{_where(path)} in JSON: keys must be strings")
    return (k if isinstance(k, str) else json.dumps(k)), key


def _toml_leaf(obj: Any, path: str) -> Any:
    if isinstance(obj, (bool, str, int, float, _dt.datetime, _dt.date, _dt.time)):
        return obj
    if obj is None:
        raise ValueError(f"TOML has no null: the None{_where(path)} inside an array cannot be written")
    return _GO_ON


def _toml_key(key: Any, path: str) -> tuple[str, Any]:
    k = key.item() if isinstance(key, np.generic) else key
    if not isinstance(k, str):
        raise TypeError(f"cannot use the key {key!r}{_where(path)} in TOML: keys must be strings")
    return k, k


@dataclasses.dataclass(frozen=True)
class _Format:
    """How :func:`_plain` writes for one file format: its leaves and keys, and what a table does with a
    ``None`` value (TOML has no null: left out) and with keys that collide once written (JSON: refused)."""

    name: str
    leaf: Any
    key: Any
    drop_none_values: bool
    unique_keys: bool


_JSON = _Format("JSON", _json_leaf, _json_key, drop_none_values=False, unique_keys=True)
_TOML = _Format("TOML", _toml_leaf, _toml_key, drop_none_values=True, unique_keys=False)


def _plain(obj: Any, path: str, fmt: _Format) -> Any:
    """The plain types of ``fmt`` (JSON or TOML) from numpy, tuples, sets, dataclasses, paths, enums;
    ``path`` says where ``obj`` sits, for the messages."""
    leaf = fmt.leaf(obj, path)
    if leaf is not _GO_ON:
        return leaf
    if isinstance(obj, np.generic):
        if isinstance(obj, np.complexfloating):
            raise TypeError(f"cannot write the complex number {obj!r}{_where(path)} to {fmt.name}")
        if isinstance(obj, np.datetime64):
            return str(obj)
        return _plain(obj.item(), path, fmt)
    if isinstance(obj, enum.Enum):
        return _plain(obj.value, path, fmt)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for key, value in obj.items():
            sk, label = fmt.key(key, path)
            if value is None and fmt.drop_none_values:
                continue
            if fmt.unique_keys and sk in out:
                raise ValueError(f"the keys{_where(path)} collide as {fmt.name} strings: {sk!r} appears twice")
            out[sk] = _plain(value, f"{path}[{label!r}]", fmt)
        return out
    if isinstance(obj, (set, frozenset)):
        try:
            obj = sorted(obj)
        except TypeError:
            obj = list(obj)
    if isinstance(obj, (list, tuple)):
        return [_plain(v, f"{path}[{i}]", fmt) for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray) or hasattr(obj, "__array__"):
        arr = np.asarray(obj)
        if np.iscomplexobj(arr):
            raise TypeError(f"cannot write the complex array{_where(path)} to {fmt.name}")
        return _plain(arr.tolist(), path, fmt)
    raise TypeError(f"cannot write an object of type {type(obj).__name__}{_where(path)} to {fmt.name}")


def jsonable(obj: Any, path: str = "") -> Any:
    """Plain JSON types from numpy, dataclasses, paths, enums; NaN and +-inf become ``None``."""
    return _plain(obj, path, _JSON)


def tomlable(obj: Any, path: str = "") -> Any:
    """Plain TOML types from numpy, tuples, dataclasses, paths, enums; ``None`` values are dropped from tables."""
    return _plain(obj, path, _TOML)
