"""Argument checks shared by the public API: messages name the argument, the value and the fix.

One typed checker per kind of argument; each returns the value converted to its canonical type
(``float``, ``int``, ``(3,)`` array, :class:`numpy.random.Generator`) or raises ``ValueError``
(``TypeError`` never leaks out of a checker: a wrong type is a bad value here). Numbers must be
real numbers: strings (``tol="0.001"``) and booleans are rejected rather than converted, NaN and
infinity are rejected unless a checker says otherwise.
"""

from __future__ import annotations

import numbers

import numpy as np


def _describe(value) -> str:
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""


def real(value, name: str, unit: str = "", *, allow_inf: bool = False) -> float:
    """Return ``value`` as a float; ``ValueError`` unless it is a real number (not a string or bool), finite
    unless ``allow_inf``, never NaN."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.ndarray)):
        raise ValueError(f"{name} must be a number{_unit(unit)}, got {type(value).__name__} {_describe(value)}"
                         + ("; pass a float, not a string" if isinstance(value, str) else ""))
    if isinstance(value, np.ndarray):
        if value.shape != () or value.dtype.kind not in "iuf":
            raise ValueError(f"{name} must be a single number{_unit(unit)}, got an array of shape "
                             f"{value.shape} and dtype {value.dtype}")
        value = value.item()
    v = float(value)
    if np.isnan(v) or (np.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be a finite number{_unit(unit)}, got {_describe(value)}")
    return v


def positive(value, name: str, unit: str = "") -> float:
    """Return ``value`` as a float, raising ``ValueError`` unless it is a finite real number > 0."""
    v = real(value, name, unit)
    if v <= 0:
        raise ValueError(f"{name} must be > 0{_unit(unit)}, got {_describe(value)}")
    return v


def nonnegative(value, name: str, unit: str = "") -> float:
    """Return ``value`` as a float, raising ``ValueError`` unless it is a finite real number >= 0."""
    v = real(value, name, unit)
    if v < 0:
        raise ValueError(f"{name} must be >= 0{_unit(unit)}, got {_describe(value)}")
    return v


def in_range(value, name: str, low: float, high: float, unit: str = "", *, low_open: bool = False,
             high_open: bool = False) -> float:
    """Return ``value`` as a float in [low, high] (open ends on request), else ``ValueError``."""
    v = real(value, name, unit)
    lo_ok = v > low if low_open else v >= low
    hi_ok = v < high if high_open else v <= high
    if not (lo_ok and hi_ok):
        iv = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ValueError(f"{name} must lie in {iv}{_unit(unit)}, got {_describe(value)}")
    return v


def probability(value, name: str) -> float:
    """Return ``value`` as a float in [0, 1], else ``ValueError``."""
    return in_range(value, name, 0.0, 1.0)


def rtol(value, name: str = "rtol") -> float:
    """A relative integration tolerance: a finite float in (0, 0.1]."""
    v = real(value, name)
    if not 0 < v <= 0.1:
        raise ValueError(f"{name} must be a relative tolerance in (0, 0.1], e.g. 1e-9, got {_describe(value)}")
    return v


def integer(value, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """Return ``value`` as an int (integral floats such as ``1e3`` are accepted), else ``ValueError``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.ndarray)):
        raise ValueError(f"{name} must be an integer, got {type(value).__name__} {_describe(value)}")
    if isinstance(value, np.ndarray):
        if value.shape != () or value.dtype.kind not in "iuf":
            raise ValueError(f"{name} must be a single integer, got an array of shape {value.shape}")
        value = value.item()
    if isinstance(value, numbers.Integral):
        i = int(value)
    else:
        f = float(value)
        if not np.isfinite(f) or not f.is_integer():
            raise ValueError(f"{name} must be an integer, got {_describe(value)}")
        i = int(f)
    if minimum is not None and i < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {_describe(value)}")
    if maximum is not None and i > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {_describe(value)}")
    return i


def positive_int(value, name: str) -> int:
    """An int >= 1."""
    return integer(value, name, minimum=1)


def nonnegative_int(value, name: str) -> int:
    """An int >= 0."""
    return integer(value, name, minimum=0)


def boolean(value, name: str) -> bool:
    """``True``/``False`` (or a NumPy bool); anything else (``"no"``, 0, None) raises ``ValueError``."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be True or False, got {type(value).__name__} {_describe(value)}")


def choice(value, name: str, options) -> str:
    """``value`` if it is one of ``options`` (strings), else ``ValueError`` listing them."""
    opts = tuple(options)
    if not isinstance(value, str) or value not in opts:
        raise ValueError(f"{name}={_describe(value)}: use one of {', '.join(repr(o) for o in opts)}")
    return value


def seed(value, name: str = "seed") -> np.random.Generator:
    """A NumPy ``Generator`` from ``None`` (fresh entropy), an int >= 0, a ``SeedSequence`` or a ``Generator``
    (returned as is, so the caller's stream advances)."""
    if isinstance(value, np.random.Generator):
        return value
    if value is None or isinstance(value, np.random.SeedSequence):
        return np.random.default_rng(value)
    i = integer(value, name)
    if i < 0:
        raise ValueError(f"{name} must be None, an int >= 0 or a numpy.random.Generator, got {_describe(value)}")
    return np.random.default_rng(i)


def vector3(value, name: str, unit: str = "m") -> np.ndarray:
    """A (3,) finite float array (a copy), else ``ValueError`` naming the shape or the bad entry."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers{_unit(unit)}, got {type(value).__name__} "
                         f"{_describe(value)}") from None
    if isinstance(value, (str, bytes)) or a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,){_unit(unit)}, got {_describe(value)} "
                         f"(shape {np.shape(a)})")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite{_unit(unit)}, got {a.tolist()}")
    return a


def float_array(value, name: str, what: str, fix: str = "") -> np.ndarray:
    """``value`` as a float64 array (no copy when it already is one), else ``ValueError``.

    Strings are refused before NumPy sees them (``np.asarray("1e3", float)`` would parse one); anything NumPy
    cannot convert gets ``"{name} must be {what}, got <type> <value>[; fix]"``. Shape and finiteness are the
    caller's to check.
    """
    hint = f"; {fix}" if fix else ""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {what}, got the string {_describe(value)}{hint}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {type(value).__name__} {_describe(value)}{hint}") from None


def as_points(r, name: str = "r") -> tuple[np.ndarray, bool]:
    """Return ``r`` as a C-contiguous (n, 3) float array and whether it was a single (3,) point.

    Raises
    ------
    ValueError
        If ``r`` is not (3,) or (n, 3) numbers, or holds a NaN or infinity.
    """
    a = float_array(r, name, "(3,) or (n, 3) numbers [m]")
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (n, 3) [m], got shape {np.shape(a)}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a).all(axis=1)).ravel()
        raise ValueError(f"{name} holds non-finite values at row(s) {bad[:5].tolist()}: {a[bad[0]].tolist()}; "
                         "pass finite coordinates in metres")
    return np.ascontiguousarray(a), single


def body(value, name: str = "body"):
    """``value`` if it is a :class:`hopopt.Body`, else ``ValueError`` saying how to build one."""
    from .body import Body

    if not isinstance(value, Body):
        raise ValueError(f"{name} must be a hopopt Body (e.g. hopopt.bodies.sphere(), Body.from_file(...)), got "
                         f"{type(value).__name__} {_describe(value)}")
    return value


def optional(check, value, *args, **kwargs):
    """``None`` when ``value`` is None, else ``check(value, *args, **kwargs)``."""
    return None if value is None else check(value, *args, **kwargs)


def options_object(value, cls, name: str):
    """``value`` as an options dataclass ``cls``: None (its defaults), a ``cls``, or a dict of its fields.

    Unknown dict keys and other types raise ``ValueError`` naming ``name``, the keys and the fields.
    """
    from dataclasses import fields

    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        known = [f.name for f in fields(cls)]
        unknown = set(value) - set(known)
        if unknown:
            raise ValueError(f"{name} has unknown keys {sorted(unknown)}: use the fields of {cls.__name__} "
                             f"({', '.join(known)})")
        return cls(**value)
    raise ValueError(f"{name} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")


def options_with_deprecated(func: str, groups: dict, deprecated: dict, *, warn: bool = True,
                            stacklevel: int = 3) -> dict:
    """Options objects of a call with its old flat keywords folded in (the deprecation release of a wide signature).

    ``groups``: keyword -> (options dataclass, value as given: None, an instance or a dict of its fields);
    ``deprecated``: old keyword -> value, each a field of one of the classes (the first that has it), else
    ``TypeError``. With ``warn`` each old keyword warns with its new spelling (``f(max_iter=...)`` is deprecated,
    use ``f(..., options=Opts(max_iter=...))``); without, they are translated silently (a flat settings dict).
    Returns keyword -> options object.
    """
    import warnings
    from dataclasses import fields, replace

    out = {k: options_object(v, cls, k) for k, (cls, v) in groups.items()}
    owner: dict = {}
    for k, (cls, _) in groups.items():
        for f in fields(cls):
            owner.setdefault(f.name, k)
    unknown = sorted(set(deprecated) - set(owner))
    if unknown:
        raise TypeError(f"{func}() got unexpected keyword argument(s) {unknown}")
    moved: dict = {k: {} for k in groups}
    for old, value in deprecated.items():
        k = owner[old]
        if warn:
            warnings.warn(f"{func}({old}=...) is deprecated, use {func}(..., {k}={groups[k][0].__name__}({old}=...))",
                          DeprecationWarning, stacklevel=stacklevel)
        moved[k][old] = value
    return {k: (replace(out[k], **kw) if kw else out[k]) for k, kw in moved.items()}
