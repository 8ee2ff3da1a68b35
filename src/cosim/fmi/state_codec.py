"""Serialized FMU states that cannot run code: a checked header, then data only.

A state's bytes (fmi2SerializeFMUstate) may come from anywhere: a file, a network, a host
that mixed up two FMUs. Unpickling them would run whatever they name, and a checksum
anyone can compute authenticates nothing. So a state is written as data and read back by
a decoder that only builds values:

    MAGIC  format version (u16)  SHA-256 of the rest  header length (u32)  header (JSON)
    body length (u32)  body (JSON)  arrays (raw little-endian bytes)

- The SHA-256 finds accidental damage (a flipped bit, a truncated file). It authenticates
  nothing: anyone can compute it. What keeps a crafted state harmless is the decoder.

- The header names the model and the build (`identity`, e.g. the bundle's digest). It is
  checked before a byte of the body is looked at: a state of another FMU, another build or
  another format version is refused with the reason.
- The body is a JSON tree of tagged values: numbers, strings, None, booleans, lists,
  tuples, sets, dicts (as key/value pairs, so keys may be tuples), NumPy arrays of plain
  numbers (their bytes after the body), NumPy random generators (their bit generator's
  name and state), and objects of the FMU's own classes.
- An object is rebuilt without calling any of its code: `object.__new__(cls)` and its
  attributes set. `cls` must be a class of this package (the bundle the decoder lives
  in), already imported, and found by its module and qualified name; an enum member is
  looked up by value. Nothing is imported and nothing else is called.

Floats travel as JSON numbers (Python writes the shortest repr, which reads back to the
same bits); NaN and the infinities as Python's JSON spells them.
"""

from __future__ import annotations

import enum
import hashlib
import json
import struct
import sys
from typing import Any

import numpy as np

MAGIC = b"cosim-fmu-state\n"
FORMAT = 2  # 1 was the pickled state (refused: it ran code)
PACKAGE = __name__.split(".")[0]  # "cosim", or the bundle's "cosim_fmu_<digest>"
ARRAY_KINDS = "biufc"  # booleans, integers, floats, complex: no objects, no strings
BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")
MAX_DEPTH = 64
_U16, _U32 = struct.Struct("<H"), struct.Struct("<I")
DIGEST = hashlib.sha256().digest_size


class BadStateError(ValueError):
    """The bytes are not a usable state of this FMU; the message says why."""


def encode(state: Any, model: str, identity: str) -> bytes:
    """The bytes of `state`, a state of `model` as built by `identity`."""
    arrays: list[bytes] = []
    body = json.dumps(_tree(state, arrays, 0), separators=(",", ":")).encode()
    header = json.dumps({"model": model, "identity": identity,
                         "arrays": [len(a) for a in arrays]}).encode()
    rest = b"".join([_U32.pack(len(header)), header, _U32.pack(len(body)), body, *arrays])
    return b"".join([MAGIC, _U16.pack(FORMAT), hashlib.sha256(rest).digest(), rest])


def decode(data: bytes, model: str, identity: str) -> Any:
    """The state in `data`, or BadStateError saying why it is not one of `model`'s."""
    view = memoryview(data)
    if not data.startswith(MAGIC):
        raise BadStateError("the bytes are not a serialized cosim FMU state")
    at = len(MAGIC)
    (version,) = _unpack(_U16, view, at)
    if version != FORMAT:
        raise BadStateError(f"the state is in format {version}, this FMU reads format "
                           f"{FORMAT} only")
    at += _U16.size
    digest = bytes(view[at:at + DIGEST])
    at += DIGEST
    if len(digest) < DIGEST or hashlib.sha256(view[at:]).digest() != digest:
        raise BadStateError("the state is damaged (truncated, or its bytes changed)")
    header, at = _chunk(view, at)
    try:
        head = json.loads(bytes(header))
        sizes = [int(n) for n in head["arrays"]]
        named, built = str(head["model"]), str(head["identity"])
    except (ValueError, KeyError, TypeError) as error:
        raise BadStateError(f"the state's header is damaged ({error})") from None
    if named != model:
        raise BadStateError(f"a state of {named}, not of {model}")
    if built != identity:
        raise BadStateError(f"a state of another build of {model} ({built}, this is "
                           f"{identity})")
    body, at = _chunk(view, at)
    if any(n < 0 for n in sizes) or at + sum(sizes) != len(data):
        raise BadStateError("the state's length does not match its header")
    blobs, offset = [], at
    for n in sizes:
        blobs.append(view[offset:offset + n])
        offset += n
    try:
        return _value(json.loads(bytes(body)), blobs, 0)
    except BadStateError:
        raise
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as error:
        raise BadStateError(f"the state's body is damaged ({type(error).__name__}: "
                           f"{error})") from None


def _unpack(format_: struct.Struct, view: memoryview, at: int) -> tuple:
    if at + format_.size > len(view):
        raise BadStateError("the state is truncated")
    return format_.unpack_from(view, at)


def _chunk(view: memoryview, at: int) -> tuple[memoryview, int]:
    (n,) = _unpack(_U32, view, at)
    at += _U32.size
    if at + n > len(view):
        raise BadStateError("the state is truncated")
    return view[at:at + n], at + n


# ---- writing ----------------------------------------------------------------------------
def _tree(value: Any, arrays: list[bytes], depth: int) -> Any:
    if depth > MAX_DEPTH:
        raise TypeError("the state is nested too deeply to serialize")
    kind = type(value)
    if value is None or kind in (bool, int, float, str):
        return value
    depth += 1
    if kind is list:
        return {"l": [_tree(v, arrays, depth) for v in value]}
    if kind is tuple:
        return {"t": [_tree(v, arrays, depth) for v in value]}
    if kind in (set, frozenset):
        return {"s": [_tree(v, arrays, depth) for v in sorted(value, key=repr)],
                "frozen": kind is frozenset}
    if kind is dict:
        return {"d": [[_tree(k, arrays, depth), _tree(v, arrays, depth)]
                      for k, v in value.items()]}
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in ARRAY_KINDS or value.dtype.hasobject:
            raise TypeError(f"an array of {value.dtype} cannot be serialized")
        little = value.astype(value.dtype.newbyteorder("<"), copy=False)
        arrays.append(np.ascontiguousarray(little).tobytes())
        return {"a": len(arrays) - 1, "dtype": little.dtype.str, "shape": list(value.shape)}
    if isinstance(value, np.generic):
        return _tree(value.item(), arrays, depth - 1)
    if kind is np.random.Generator:
        bits = value.bit_generator
        return {"g": type(bits).__name__, "state": _tree(bits.state, arrays, depth)}
    if kind is complex:
        return {"c": [value.real, value.imag]}
    module = getattr(kind, "__module__", "")
    if module.split(".")[0] != PACKAGE:
        raise TypeError(f"a {module}.{kind.__qualname__} cannot be serialized")
    name = f"{module}:{kind.__qualname__}"
    if isinstance(value, enum.Enum):
        return {"e": name, "value": _tree(value.value, arrays, depth)}
    if isinstance(value, tuple):  # a named tuple
        return {"n": name, "items": [_tree(v, arrays, depth) for v in value]}
    attributes = getattr(value, "__dict__", None)
    if attributes is None or kind.__new__ is not object.__new__:
        raise TypeError(f"a {name} (no plain attributes) cannot be serialized")
    return {"o": name, "attrs": {k: _tree(v, arrays, depth) for k, v in attributes.items()}}


# ---- reading: builds values, calls nothing of theirs ------------------------------------
def _class(name: str) -> type:
    module_name, _, qualname = name.partition(":")
    if module_name.split(".")[0] != PACKAGE:
        raise BadStateError(f"the state names {name}, which is not of this FMU")
    module = sys.modules.get(module_name)  # never imported here
    found: Any = module
    for part in qualname.split("."):
        found = vars(found).get(part) if found is not None else None
    if not isinstance(found, type) or found.__module__ != module_name:
        raise BadStateError(f"the state names {name}, which this FMU does not have")
    return found


def _value(node: Any, blobs: list[memoryview], depth: int) -> Any:
    if depth > MAX_DEPTH:
        raise BadStateError("the state is nested too deeply")
    if node is None or type(node) in (bool, int, float, str):
        return node
    if type(node) is not dict:
        raise BadStateError(f"the state holds a bare {type(node).__name__}")
    depth += 1
    if "l" in node:
        return [_value(v, blobs, depth) for v in node["l"]]
    if "t" in node:
        return tuple(_value(v, blobs, depth) for v in node["t"])
    if "s" in node:
        items = (_value(v, blobs, depth) for v in node["s"])
        return frozenset(items) if node.get("frozen") else set(items)
    if "d" in node:
        return {_value(k, blobs, depth): _value(v, blobs, depth) for k, v in node["d"]}
    if "a" in node:
        dtype = np.dtype(str(node["dtype"]))
        if dtype.kind not in ARRAY_KINDS or dtype.hasobject:
            raise BadStateError(f"the state holds an array of {dtype}")
        shape = tuple(int(n) for n in node["shape"])
        array = np.frombuffer(blobs[int(node["a"])], dtype=dtype)
        return array.reshape(shape).astype(dtype.newbyteorder("="))  # a writable copy
    if "g" in node:
        if node["g"] not in BIT_GENERATORS:
            raise BadStateError(f"the state names the bit generator {node['g']!r}")
        bits = getattr(np.random, node["g"])()
        bits.state = _value(node["state"], blobs, depth)
        return np.random.Generator(bits)
    if "c" in node:
        real, imag = node["c"]
        return complex(float(real), float(imag))
    if "e" in node:
        cls = _class(str(node["e"]))
        if not issubclass(cls, enum.Enum):
            raise BadStateError(f"{node['e']} is not an enumeration")
        return cls(_value(node["value"], blobs, depth))  # a lookup, no code of the state's
    if "n" in node:
        cls = _class(str(node["n"]))
        if not (issubclass(cls, tuple) and hasattr(cls, "_fields")):
            raise BadStateError(f"{node['n']} is not a named tuple")
        return tuple.__new__(cls, [_value(v, blobs, depth) for v in node["items"]])
    if "o" in node:
        cls = _class(str(node["o"]))
        if cls.__new__ is not object.__new__ or issubclass(cls, BaseException):
            raise BadStateError(f"{node['o']} is not a plain class")
        made = object.__new__(cls)
        attributes = node["attrs"]
        if type(attributes) is not dict:
            raise BadStateError(f"the attributes of {node['o']} are damaged")
        made.__dict__.update({str(k): _value(v, blobs, depth) for k, v in attributes.items()})
        return made
    raise BadStateError(f"the state holds an unknown value {sorted(node)}")
