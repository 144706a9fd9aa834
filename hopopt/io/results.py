"""Result objects on disk: a JSON file (scalars, small arrays, structure) and an NPZ file beside it.

:func:`save_result` stores any hopopt result dataclass (:class:`~hopopt.hop.HopResult`,
:class:`~hopopt.planning.PlanResult`, :class:`~hopopt.swarm.SwarmResult`,
:class:`~hopopt.localization.track.TrackResult`, ...) generically, field by field and recursively
(lists, tuples, dicts and nested result dataclasses). :func:`load_result` rebuilds it.

Round trips are exact:

* Python floats are written with ``repr`` (the shortest string that reads back to the same
  float64); NaN and infinities as ``{"__float__": "nan"}`` so the JSON stays strict.
* Arrays with at most :data:`INLINE_MAX` elements (float64/32/16, integer, boolean, string) are
  written inline with their dtype and shape (floats by ``repr`` again, non-finite ones as the
  strings ``"nan"``, ``"inf"``, ``"-inf"``).
* Larger arrays (trajectories, positions), complex, extended-precision and byte-string arrays go
  into ``<name>.npz`` (binary, bit-identical); the JSON holds their key, dtype and shape.

What is not stored: private fields (name starting with ``_``, e.g. a hop's dense-output
interpolant and body) and, unless ``internals=True``, fields declared with ``repr=False``
(search internals such as ``PlanResult.stage_results``). They get their defaults on loading, so
e.g. ``HopResult.state_at`` of a loaded hop raises; ``states`` (the integrator steps) is kept.

Example
-------
>>> from hopopt import bodies, solve_hop
>>> from hopopt.io.results import save_result, load_result
>>> b = bodies.sphere(100, 2).with_gravity("point_mass")        # doctest: +SKIP
>>> hop = solve_hop(b, r0, rf, 600.0)                            # doctest: +SKIP
>>> save_result(hop, "out/hop.json")  # writes out/hop.json and out/hop.npz   # doctest: +SKIP
>>> same = load_result("out/hop.json")                           # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import math
import os
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: file format tag and version written into every result file
FORMAT = "hopopt-result"
VERSION = 1
#: arrays with at most this many elements are written inline in the JSON (larger ones go to the NPZ)
INLINE_MAX = 64
#: only classes from these packages are rebuilt by :func:`load_result`
TRUSTED_PREFIXES = ("hopopt.",)


class ResultFileError(ValueError):
    """A result file that cannot be read (wrong format, missing NPZ, unknown class)."""


# ------------------------------------------------------------------ encoding
class _Encoder:
    def __init__(self, internals: bool):
        self.internals = internals
        self.arrays: dict[str, np.ndarray] = {}

    def array(self, a: np.ndarray):
        if a.dtype.kind == "O":
            return {"__ndarray_object__": [self.value(x) for x in a.ravel().tolist()], "shape": list(a.shape)}
        if a.dtype.kind == "f" and a.dtype.itemsize <= 8 and a.size <= INLINE_MAX:
            data = [x if math.isfinite(x) else repr(x) for x in a.ravel().tolist()]
            return {"__ndarray__": "inline", "dtype": a.dtype.str, "shape": list(a.shape), "data": data}
        if a.dtype.kind in "fcVmMS" or a.size > INLINE_MAX:
            key = f"a{len(self.arrays)}"
            self.arrays[key] = a
            return {"__ndarray__": "npz", "key": key, "dtype": a.dtype.str, "shape": list(a.shape)}
        return {"__ndarray__": "inline", "dtype": a.dtype.str, "shape": list(a.shape), "data": a.ravel().tolist()}

    def value(self, v):  # noqa: PLR0911 - one branch per type
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, np.generic):
            if isinstance(v, np.bool_):
                return {"__npscalar__": "|b1", "value": bool(v)}
            return {"__npscalar__": v.dtype.str, "value": self.value(v.item())}
        if isinstance(v, int):
            return v
        if isinstance(v, float):
            return v if math.isfinite(v) else {"__float__": repr(v)}
        if isinstance(v, complex):
            return {"__complex__": [self.value(v.real), self.value(v.imag)]}
        if isinstance(v, np.ndarray):
            return self.array(v)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return self.dataclass(v)
        if isinstance(v, list):
            return [self.value(x) for x in v]
        if isinstance(v, tuple):
            return {"__tuple__": [self.value(x) for x in v]}
        if isinstance(v, dict):
            if all(isinstance(k, str) and not k.startswith("__") for k in v):
                return {k: self.value(x) for k, x in v.items()}
            return {"__dict_items__": [[self.value(k), self.value(x)] for k, x in v.items()]}
        if isinstance(v, Path):
            return {"__path__": str(v)}
        raise TypeError(f"cannot store a value of type {type(v).__module__}.{type(v).__qualname__}")

    def dataclass(self, obj):
        cls = type(obj)
        out = {}
        for f in dataclasses.fields(obj):
            if f.name.startswith("_") or (not f.repr and not self.internals):
                continue
            try:
                out[f.name] = self.value(getattr(obj, f.name))
            except TypeError as exc:
                raise TypeError(f"{cls.__qualname__}.{f.name}: {exc}") from None
        return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}", "fields": out}


# ------------------------------------------------------------------ decoding
def _resolve_class(qualname: str):
    module, _, name = qualname.partition(":")
    if not module.startswith(TRUSTED_PREFIXES) and module != "hopopt":
        raise ResultFileError(f"result file names class {qualname!r}, outside {TRUSTED_PREFIXES}: refusing to "
                              "build it")
    try:
        obj = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ResultFileError(f"result class {qualname!r} is not available in this hopopt ({exc})") from None
    if not dataclasses.is_dataclass(obj):
        raise ResultFileError(f"{qualname!r} is not a dataclass")
    return obj


class _Decoder:
    def __init__(self, arrays):
        self.arrays = arrays

    def value(self, v):  # noqa: PLR0911
        if isinstance(v, list):
            return [self.value(x) for x in v]
        if not isinstance(v, dict):
            return v
        if "__dataclass__" in v:
            cls = _resolve_class(v["__dataclass__"])
            vals = {k: self.value(x) for k, x in v["fields"].items()}
            fs = {f.name: f for f in dataclasses.fields(cls)}
            unknown = sorted(set(vals) - set(fs))
            if unknown:
                log.warning("%s: ignoring fields %s unknown to this version", cls.__qualname__, unknown)
            obj = cls(**{k: x for k, x in vals.items() if k in fs and fs[k].init})
            for k, x in vals.items():
                if k in fs and not fs[k].init:
                    object.__setattr__(obj, k, x)
            return obj
        if "__ndarray__" in v:
            dtype, shape = np.dtype(v["dtype"]), tuple(v["shape"])
            if v["__ndarray__"] == "npz":
                key = v["key"]
                if self.arrays is None or key not in self.arrays:
                    raise ResultFileError(f"array {key!r} missing from the NPZ file beside the JSON")
                a = self.arrays[key]
                if a.dtype != dtype or a.shape != shape:
                    raise ResultFileError(f"array {key!r}: NPZ holds {a.dtype} {a.shape}, JSON says {dtype} {shape}")
                return a
            return np.array(v["data"], dtype=dtype).reshape(shape)
        if "__ndarray_object__" in v:
            items = [self.value(x) for x in v["__ndarray_object__"]]
            a = np.empty(len(items), dtype=object)
            a[:] = items
            return a.reshape(tuple(v["shape"]))
        if "__float__" in v:
            return float(v["__float__"])
        if "__npscalar__" in v:
            return np.dtype(v["__npscalar__"]).type(self.value(v["value"]))
        if "__complex__" in v:
            re, im = (self.value(x) for x in v["__complex__"])
            return complex(re, im)
        if "__tuple__" in v:
            return tuple(self.value(x) for x in v["__tuple__"])
        if "__dict_items__" in v:
            return {_hashable(self.value(k)): self.value(x) for k, x in v["__dict_items__"]}
        if "__path__" in v:
            return Path(v["__path__"])
        return {k: self.value(x) for k, x in v.items()}


def _hashable(k):
    return tuple(k) if isinstance(k, list) else k


# ------------------------------------------------------------------ public API
def _paths(path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix.lower() == ".npz":
        p = p.with_suffix(".json")
    elif p.suffix.lower() != ".json":
        p = p.with_name(p.name + ".json")
    return p, p.with_suffix(".npz")


def save_result(result, path, *, internals: bool = False) -> list[Path]:
    """Write a result dataclass to ``path`` (``.json``) and its arrays to the ``.npz`` beside it.

    Parameters
    ----------
    result : dataclass instance
        HopResult, PlanResult, SwarmResult, TrackResult or any dataclass whose fields are
        numbers, strings, arrays, lists/tuples/dicts of those, or nested dataclasses.
    path : str or Path
        JSON file; ``.json`` is appended when missing. The NPZ file has the same stem. Parent
        folders are created.
    internals : bool
        Also store fields declared ``repr=False`` (search internals); private fields are never stored.

    Returns
    -------
    list of Path
        Files written (the JSON, then the NPZ when there are binary arrays). A stale NPZ from an
        earlier save to the same name is removed when none is needed.

    Raises
    ------
    TypeError
        ``result`` is not a dataclass, or a field holds a value that cannot be stored (the message
        names the field).
    """
    if not dataclasses.is_dataclass(result) or isinstance(result, type):
        raise TypeError(f"result must be a dataclass instance (e.g. HopResult), got {type(result).__name__}")
    jpath, npath = _paths(path)
    enc = _Encoder(internals)
    data = enc.dataclass(result)
    doc = {"format": FORMAT, "version": VERSION, "type": data["__dataclass__"],
           "npz": npath.name if enc.arrays else None, "result": data}
    jpath.parent.mkdir(parents=True, exist_ok=True)
    written = []
    if enc.arrays:
        tmp = npath.with_name(npath.stem + ".tmp.npz")
        np.savez_compressed(tmp, allow_pickle=False, **enc.arrays)
        os.replace(tmp, npath)
    elif npath.exists():
        npath.unlink()
    tmp = jpath.with_name(jpath.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    os.replace(tmp, jpath)
    written.append(jpath)
    if enc.arrays:
        written.append(npath)
    log.info("saved %s to %s (%d arrays in NPZ)", type(result).__name__, jpath, len(enc.arrays))
    return written


def load_result(path):
    """Read a result written by :func:`save_result`.

    Parameters
    ----------
    path : str or Path
        The JSON file (or the NPZ, or the name without suffix).

    Returns
    -------
    dataclass instance
        Same class and field values (bit-identical floats) as the saved object; unstored fields
        (private, ``repr=False``) have their defaults.

    Raises
    ------
    FileNotFoundError
        No such JSON file.
    ResultFileError
        Not a hopopt result file, missing NPZ, or a class this hopopt does not have.
    """
    jpath, _ = _paths(path)
    if not jpath.exists():
        raise FileNotFoundError(f"result file {jpath} not found")
    try:
        doc = json.loads(jpath.read_text())
    except json.JSONDecodeError as exc:
        raise ResultFileError(f"{jpath} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ResultFileError(f"{jpath} is not a hopopt result file (no 'format': {FORMAT!r})")
    if doc.get("version", 0) > VERSION:
        raise ResultFileError(f"{jpath} has format version {doc['version']}; this hopopt reads <= {VERSION}")
    arrays = None
    if doc.get("npz"):
        npath = jpath.with_name(doc["npz"])
        if not npath.exists():
            raise ResultFileError(f"{jpath} needs {npath}, which is missing (keep the two files together)")
        with np.load(npath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    return _Decoder(arrays).value(doc["result"])


def result_summary(result) -> dict:
    """JSON-ready scalars of a result (numbers, strings, booleans; arrays and nested objects left out)."""
    out = {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if f.name.startswith("_"):
            continue
        if isinstance(v, (bool, str, int)) or v is None:
            out[f.name] = v
        elif isinstance(v, (float, np.floating)):
            out[f.name] = float(v) if math.isfinite(v) else None
    return out
