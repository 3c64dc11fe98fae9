"""JSON encoding of the recorder's messages: compact, NaN-free, NumPy-aware."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import orjson


def vec3(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    """A 3-vector as the ``{x, y, z}`` object of Foxglove's Vector3 (plots address ``.x``)."""
    c = v.tolist() if isinstance(v, np.ndarray) else v
    return {"x": float(c[0]), "y": float(c[1]), "z": float(c[2])}


def finite_or_none(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None``."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj


#: One encoder for every message (``json.dumps`` with options builds a new one per call);
#: the recorder's messages are trees of fresh dicts and lists, never circular.
_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), check_circular=False)


def dumps(obj: dict[str, Any]) -> bytes:
    """Compact JSON; NaN and inf become ``null`` (JSON has neither; Foxglove rejects them).

    Encoded by orjson (which writes non-finite floats as ``null`` itself, and NumPy arrays
    and scalars as lists and numbers); what it refuses (e.g. an object it does not know)
    goes through the standard library's encoder, which raises as it always did.
    """
    try:
        return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:
        pass
    return stdlib_dumps(obj)


def stdlib_dumps(obj: dict[str, Any]) -> bytes:
    """:func:`dumps` with the standard library's encoder (the fallback, and its test oracle)."""
    try:
        text = _ENCODER.encode(obj)
    except ValueError:
        text = _ENCODER.encode(finite_or_none(obj))
    return text.encode()


def plain(value: Any) -> Any:
    """NumPy scalars and arrays to JSON-able Python values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value
