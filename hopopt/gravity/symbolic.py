"""CasADi forms of a body's gravity: r (3,) -> (U, g (3,)), differentiable.

Two constructions, both returned as a named :class:`casadi.Function`:

``kind="callback"``
    A :class:`casadi.Callback` around ``body.gravity.evaluate`` (any
    :class:`~hopopt.gravity.model.GravityModel`: exact, fast, point mass). Its
    Jacobian is a second callback that returns the analytic gradient tensor, so
    ``jacobian(g, r)`` is the tensor at the cost of one tensor evaluation;
    higher derivatives fall back to finite differences of that tensor.
    Evaluation cost: the numeric model plus ~20-40 us of CasADi/Python glue.

``kind="symbolic"``
    The Werner & Scheeres sums written as three SX kernels, one named
    ``casadi.Function`` each (``poly_vertex`` per vertex, ``poly_edge`` per
    edge, ``poly_facet`` per facet), ``map``-ped over the mesh with the
    per-edge and per-facet constants embedded as ``DM`` and summed. The whole
    graph is CasADi, so every derivative order is exact (the tensor is the AD
    Jacobian of g). Exact polyhedral bodies only. Beyond
    :data:`~hopopt._config.GRAVITY_MULTIPOLE_FACTOR` radii it switches to the
    same mass + dipole + quadrupole expansion as the numeric model; between
    :data:`~hopopt._config.GRAVITY_LONG_DOUBLE_FACTOR` radii and that shell
    it sums in double (the numeric model uses long double there), so far from
    the body its relative error grows as ~1e-16 (distance / radius)^2.

The Python callback objects must outlive every Function that uses them, so
this module keeps them for the life of the process (a few hundred bytes each;
one set per gravity model and name, reused on later calls).

CasADi is imported only here (and in the planners that build problems).
"""

from __future__ import annotations

import logging
import threading

import casadi as ca
import numpy as np

from .. import _config
from .model import GravityModel
from .polyhedral import _PLANE_TOL, _SYM, PolyhedralGravity

log = logging.getLogger(__name__)

KINDS = ("callback", "symbolic")

# The Functions already built per (model id, kind, tensor, name), and strong
# references that keep the Python side of every Callback alive for the life of
# the process (a Function may still be in use after its cache entry is gone).
_REGISTRY: dict[tuple[int, str, bool, str], tuple[GravityModel, ca.Function]] = {}
_KEEP_ALIVE: list[list] = []
_LOCK = threading.Lock()


def _model_of(body) -> GravityModel:
    if isinstance(body, GravityModel):
        return body
    model = getattr(body, "gravity", None)
    if not isinstance(model, GravityModel):
        raise TypeError(f"body must be a hopopt.Body or a GravityModel, got {type(body).__name__}")
    return model


def _point(arg) -> np.ndarray:
    r = np.array(arg, dtype=np.float64).reshape(1, 3)
    if not np.all(np.isfinite(r)):
        raise ValueError(f"r holds non-finite values {r[0].tolist()}; pass finite coordinates in metres")
    return r


# ---------------------------------------------------------------------- callbacks
class _Base(ca.Callback):
    """Shared plumbing: one dense (3, 1) input r and fixed dense outputs.

    Numeric calls go through ``eval_buffer`` (CasADi hands over raw buffers:
    ~15 us per call instead of ~80 us with DM conversions in ``eval``).
    Subclasses implement ``_values(r) -> list of arrays``, one per output,
    each flattened column-major.
    """

    _out: tuple[tuple[str, tuple[int, int]], ...] = ()
    _in: tuple[tuple[str, tuple[int, int]], ...] = (("r", (3, 1)),)

    def __init__(self, name: str, model: GravityModel, opts: dict, keep: list,
                 inames=None, onames=None):
        ca.Callback.__init__(self)
        self._model = model
        self._keep = keep  # shared list of every callback in this family
        self._inames = list(inames) if inames else [n for n, _ in self._in]
        self._onames = list(onames) if onames else [n for n, _ in self._out]
        keep.append(self)
        self.construct(name, opts)

    def get_n_in(self):
        return len(self._in)

    def get_n_out(self):
        return len(self._out)

    def get_name_in(self, i):
        return self._inames[i]

    def get_name_out(self, i):
        return self._onames[i]

    def get_sparsity_in(self, i):
        shape = self._in[i][1]
        return ca.Sparsity.dense(*shape) if i == 0 else ca.Sparsity(*shape)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(*self._out[i][1])

    def has_eval_buffer(self):
        return True

    def eval_buffer(self, arg, res):
        values = self._values(_point(np.frombuffer(arg[0], dtype=np.float64)))
        for buf, v in zip(res, values, strict=True):
            if buf is not None and len(buf):  # outputs nobody asked for come as empty buffers
                np.frombuffer(buf, dtype=np.float64)[:] = v
        return 0

    def eval(self, arg):  # DM fallback (CasADi uses eval_buffer for numbers)
        values = self._values(_point(arg[0]))
        return [ca.DM(ca.Sparsity.dense(*shape), np.asarray(v, float).ravel().tolist())
                for (_, shape), v in zip(self._out, values, strict=True)]

    def _values(self, r: np.ndarray) -> list:  # pragma: no cover - abstract
        raise NotImplementedError


class _TensorCallback(_Base):
    """r -> (U, g, T): one tensor evaluation of the model; derivatives by finite differences."""

    _out = (("U", (1, 1)), ("g", (3, 1)), ("T", (3, 3)))

    def _values(self, r):
        ev = self._model.evaluate(r, True)
        return [ev.potential[0], ev.acceleration[0], ev.gradient[0].ravel(order="F")]


class _JacobianCallback(_Base):
    """Jacobian of (U, g) w.r.t. r: inputs (r, U, g) (outputs unused), outputs (g^T, T)."""

    _in = (("r", (3, 1)), ("out_U", (1, 1)), ("out_g", (3, 1)))
    _out = (("jac_U_r", (1, 3)), ("jac_g_r", (3, 3)))

    def _values(self, r):
        ev = self._model.evaluate(r, True)
        return [ev.acceleration[0], ev.gradient[0].ravel(order="F")]


class _FieldCallback(_Base):
    """r -> (U, g) from the model; Jacobian from the analytic tensor."""

    _out = (("U", (1, 1)), ("g", (3, 1)))

    def _values(self, r):
        ev = self._model.evaluate(r, False)
        return [ev.potential[0], ev.acceleration[0]]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        opts = dict(opts)
        opts["enable_fd"] = True  # second derivatives: finite differences of the tensor
        return _JacobianCallback(name, self._model, opts, self._keep, inames, onames)


def _wrap(name: str, cb: ca.Callback, tensor: bool) -> ca.Function:
    r = ca.MX.sym("r", 3)
    outs = cb(r)
    onames = ["U", "g", "T"] if tensor else ["U", "g"]
    return ca.Function(name, [r], list(outs), ["r"], onames)


def _callback_function(model: GravityModel, name: str, tensor: bool) -> tuple[ca.Function, list]:
    keep: list = []
    if tensor:
        cb = _TensorCallback(f"{name}_cb", model, {"enable_fd": True}, keep)
    else:
        cb = _FieldCallback(f"{name}_cb", model, {}, keep)
    return _wrap(name, cb, tensor), keep


# ---------------------------------------------------------------------- symbolic kernels
def _kernels(tensor: bool) -> tuple[ca.Function, ca.Function, ca.Function]:
    """Per-vertex, per-edge and per-facet SX kernels (one named Function each).

    ``poly_vertex(r, v) -> q = (v - r, |v - r|)`` (4,);
    ``poly_edge(qa, qb, D, len) -> (r.E.r L, E r L[, E L])``;
    ``poly_facet(q1, q2, q3, n) -> (h^2 w, n h w, w[, n n^T w])``.
    """
    r = ca.SX.sym("r", 3)
    v = ca.SX.sym("v", 3)
    rv = v - r
    vertex = ca.Function("poly_vertex", [r, v], [ca.vertcat(rv, ca.norm_2(rv))], ["r", "v"], ["q"])

    qa, qb = ca.SX.sym("qa", 4), ca.SX.sym("qb", 4)
    D = ca.SX.sym("D", 6)  # xx xy xz yy yz zz
    le = ca.SX.sym("len")
    den = qa[3] + qb[3] - le
    # On the edge segment den = 0 and E r_e = 0: the term tends to zero (x log x).
    L = ca.if_else(den > 1e-14 * le, ca.log1p(2 * le / den), 0)
    E = ca.vertcat(ca.horzcat(D[0], D[1], D[2]), ca.horzcat(D[1], D[3], D[4]), ca.horzcat(D[2], D[4], D[5]))
    x = qa[:3]
    Ex = E @ x
    eouts = [ca.dot(x, Ex) * L, Ex * L]
    enames = ["u", "g"]
    if tensor:
        eouts.append(D * L)
        enames.append("t")
    edge = ca.Function("poly_edge_t" if tensor else "poly_edge", [qa, qb, D, le], eouts,
                       ["qa", "qb", "D", "len"], enames)

    q1, q2, q3 = ca.SX.sym("q1", 4), ca.SX.sym("q2", 4), ca.SX.sym("q3", 4)
    n = ca.SX.sym("n", 3)
    p1, p2, p3 = q1[:3], q2[:3], q3[:3]
    d1, d2, d3 = q1[3], q2[3], q3[3]
    num = ca.dot(p1, ca.cross(p2, p3))
    dd = d1 * d2 * d3 + d1 * ca.dot(p2, p3) + d2 * ca.dot(p3, p1) + d3 * ca.dot(p1, p2)
    h = ca.dot(n, p1)
    # In the facet's plane (to rounding): mean of the one-sided limits, zero.
    w = ca.if_else(ca.logic_and(num != 0, ca.fabs(h) > _PLANE_TOL * (d1 + d2 + d3)), 2 * ca.atan2(num, dd), 0)
    fouts = [h * h * w, n * (h * w), w]
    fnames = ["u", "g", "w"]
    if tensor:
        fouts.append(ca.vertcat(*[n[i] * n[j] for i, j in _SYM]) * w)
        fnames.append("t")
    facet = ca.Function("poly_facet_t" if tensor else "poly_facet", [q1, q2, q3, n], fouts,
                        ["q1", "q2", "q3", "n"], fnames)
    return vertex, edge, facet


def _multipole_sx(r, moments, tensor: bool):
    """Mass + dipole + quadrupole field (same as polyhedral._multipole), CasADi expressions."""
    GM, Gd, GQ = moments
    Gd = ca.DM(Gd)
    GQ = ca.DM(GQ)
    r2 = ca.dot(r, r)
    rn = ca.sqrt(r2)
    dr = ca.dot(r, Gd)
    Qr = GQ @ r
    q = ca.dot(r, Qr)
    i3, i5, i7 = rn**-3, rn**-5, rn**-7
    U = GM / rn + dr * i3 + 0.5 * q * i5
    g = -GM * r * i3 + Gd * i3 - 3 * dr * i5 * r + Qr * i5 - 2.5 * q * i7 * r
    if not tensor:
        return U, g, None
    I3 = ca.DM.eye(3)
    rr = r @ r.T
    T = (GM * (3 * rr * i5 - I3 * i3) - 3 * (Gd @ r.T + r @ Gd.T) * i5 - 3 * dr * i5 * I3
         + 15 * dr * i7 * rr + GQ * i5 - 5 * (Qr @ r.T + r @ Qr.T) * i7 - 2.5 * q * i7 * I3
         + 17.5 * q * (rn**-9) * rr)
    return U, g, T


def _symbolic_function(model: PolyhedralGravity, name: str, tensor: bool) -> ca.Function:
    P = model.data
    nv, ne, nf = len(P.vertices), len(P.edges), len(P.faces)
    vertex, edge, facet = _kernels(tensor)
    vmap = vertex.map(f"{vertex.name()}_map", "serial", nv, [0], [])
    nout_e = edge.n_out()
    nout_f = facet.n_out()
    emap = edge.map(f"{edge.name()}_map", "serial", ne, [], list(range(nout_e)))
    fmap = facet.map(f"{facet.name()}_map", "serial", nf, [], list(range(nout_f)))

    r = ca.MX.sym("r", 3)
    Q = vmap(r, ca.DM(P.vertices.T))  # (4, nv)
    e0, e1 = P.edges[:, 0].tolist(), P.edges[:, 1].tolist()
    eo = emap(Q[:, e0], Q[:, e1], ca.DM(P.edge_dyads.T), ca.DM(P.edge_lengths[None, :]))
    F = P.faces
    fo = fmap(Q[:, F[:, 0].tolist()], Q[:, F[:, 1].tolist()], Q[:, F[:, 2].tolist()], ca.DM(P.normals.T))
    G = model.grho
    U = 0.5 * G * (eo[0] - fo[0])
    g = -G * (eo[1] - fo[1])
    outs = [U, g]
    if tensor:
        t = G * (eo[2] - fo[3])
        T = ca.vertcat(ca.horzcat(t[0], t[1], t[2]), ca.horzcat(t[1], t[3], t[4]), ca.horzcat(t[2], t[4], t[5]))
        outs.append(T)
    # Far away: the multipole expansion the numeric model uses there.
    far = ca.norm_2(r) > _config.GRAVITY_MULTIPOLE_FACTOR * model.radius
    mp = _multipole_sx(r, model._moments, tensor)
    outs = [ca.if_else(far, m, o) for m, o in zip(mp[:len(outs)], outs, strict=True)]
    onames = ["U", "g", "T"] if tensor else ["U", "g"]
    log.debug("symbolic gravity %s: %d vertices, %d edges, %d facets", name, nv, ne, nf)
    return ca.Function(name, [r], outs, ["r"], onames)


# ---------------------------------------------------------------------- public API
def _build(body, kind: str, tensor: bool, name: str) -> ca.Function:
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r}: use 'callback' or 'symbolic'")
    model = _model_of(body)
    if kind == "symbolic" and not isinstance(model, PolyhedralGravity):
        raise ValueError(
            f"kind='symbolic' needs the exact polyhedral field, but this body's gravity is "
            f"{getattr(model, 'name', type(model).__name__)!r}; use body.with_gravity('exact') or kind='callback'")
    key = (id(model), kind, tensor, name)
    with _LOCK:
        hit = _REGISTRY.get(key)
        if hit is not None and hit[0] is model:
            return hit[1]
        if kind == "callback":
            fn, keep = _callback_function(model, name, tensor)
            _KEEP_ALIVE.append(keep)
        else:
            fn = _symbolic_function(model, name, tensor)
        _REGISTRY[key] = (model, fn)
    return fn


def gravity_function(body, kind: str = "callback", *, name: str = "gravity") -> ca.Function:
    """CasADi ``Function`` ``name``: r (3,) [m] -> (U [m^2/s^2], g (3,) [m/s^2]).

    Parameters
    ----------
    body : hopopt.Body or GravityModel
        The field evaluated is ``body.gravity``.
    kind : {"callback", "symbolic"}
        See the module docstring. ``jacobian(g, r)`` is the (3, 3) gradient
        tensor [1/s^2] in both: analytic for "callback", AD for "symbolic".
    name : str
        Name of the returned Function.

    Returns
    -------
    casadi.Function
        Inputs ``["r"]``, outputs ``["U", "g"]``; usable with DM, MX (and, for
        "symbolic", inside other MX graphs, integrators and NLPs with exact
        Hessians). The same Function is returned for repeated calls.

    Raises
    ------
    ValueError
        Unknown ``kind``, or ``kind="symbolic"`` for a body whose gravity is
        not the exact polyhedral field. Evaluating a callback at a non-finite
        point raises (CasADi re-raises the ValueError as RuntimeError).

    Examples
    --------
    >>> import casadi as ca
    >>> from hopopt import bodies
    >>> f = gravity_function(bodies.cube(10.0), "symbolic")
    >>> U, g = f([20.0, 0.0, 0.0])
    >>> round(float(U), 9) > 0
    True
    """
    return _build(body, kind, False, name)


def tensor_function(body, kind: str = "callback", *, name: str = "gravity_tensor") -> ca.Function:
    """CasADi ``Function`` r (3,) [m] -> (U, g (3,), T (3, 3) [1/s^2]) in one evaluation.

    "callback" returns the model's analytic tensor (derivatives of the
    outputs by finite differences); "symbolic" uses the closed-form tensor
    sums (sum_e E_e L_e - sum_f F_f w_f) in the mapped kernels, exactly
    differentiable. See :func:`gravity_function`.
    """
    return _build(body, kind, True, name)


def release(body=None) -> int:
    """Forget cached Functions (of ``body``'s model, or all) so the next call rebuilds them; returns how many.

    Functions already handed out keep working: the Python callback objects
    behind them are never freed (a few hundred bytes each).
    """
    with _LOCK:
        if body is None:
            n = len(_REGISTRY)
            _REGISTRY.clear()
            return n
        mid = id(_model_of(body))
        keys = [k for k in _REGISTRY if k[0] == mid]
        for k in keys:
            del _REGISTRY[k]
        return len(keys)
