"""Multiple-shooting NLP over all hops with the compiled integrator's STM (the ``"stm"`` transcription).

Used by :func:`hopopt.planning.refine.refine_ipopt` (``integrator="stm"``, the default). See
``docs/refinement.md`` for the measurements behind the choices.

Transcription (per hop i, nodes r_j, j = 0 .. H):

* variables: launch velocity v_i, time of flight tau_i, and two chart coordinates (a_j, b_j) per
  free node; the hop is cut into ``m_i`` intervals, integrated one after the other by the compiled
  DOP853/RK45 of :func:`hopopt.dynamics.propagate` with the variational equations, so one CasADi
  callback returns the interval end states of every hop and, as its Jacobian, the exact derivative
  (products of the interval STMs; d/d tau from the state derivative). The interval states are not
  NLP variables (a short ballistic arc is well conditioned: single shooting per hop, intervals for
  the clearance constraint);
* nodes stay on the mesh by construction: node j is ``p_j + a t1 + b t2 + h(a, b) n`` in a chart
  about its current mesh point p_j, h the plane of p_j's facet plus a quadratic fitted to the mesh
  vertices around it (so the chart is exact inside the facet and smooth), with a trust box
  |a|, |b| <= step_j. After each solve (a chart pass) the chart points are projected onto the mesh
  (facet hand-over), the distance is the pass's residual; a node's box shrinks to half its move when
  its residual exceeds ``chart_tol`` and doubles when the box was active and the residual small;
* then a facet pass (every free node inside its own facet: the chart is the facet's plane and three
  linear constraints keep it in the triangle, so the chord bound is exact) and a fixed pass (nodes
  fixed there, cone normals recomputed at them) re-optimise v_i and tau_i, so the returned path starts
  and lands on mesh points and every constraint holds at the returned nodes (none is checked before
  the projection); when the facet pass turned its nodes' normals by more than ``NORMAL_REPASS_DEG``, or
  the fixed pass fails, the facet pass is first repeated with the new normals (``NORMAL_REPASSES`` times
  at most, back to the last converged one if a repeat fails);
* rescue (``rescue=True``): a facet pass that stalls (iteration limit, infeasible) ends with its nodes
  fixed where it stopped (projected, chords over the bound shortened inside their facets) and a fixed
  pass with a proximal term rho |x - x_k|^2 about its last iterate (the Gauss-Newton Hessian has almost
  no curvature along the times of flight, so without it Ipopt wanders along them); if that fails too,
  the times of flight are fixed at the facet iterate's and only the launches are solved;
* constraints: arrival r_i(tau_i) = r_{i+1}; launch cone v.n_i >= cos(theta) sqrt(|v|^2 + eps^2),
  same for -v_f at n_{i+1} (smooth second-order-cone form; in the chart passes n_j follows its node to
  first order, n_j + a dn/da + b dn/db normalised, the slopes by central differences of the local normals
  (:func:`normal_slopes`, ``normal_slope_step``), in the facet and fixed passes it is fixed); escape
  |v|^2 <= 2 U(p_i) (U at the pass's node); chord |r_{i+1} - r_i| <= max_hop - 2 chart_tol in the
  chart passes, max_hop (1 - 2e-6) in the facet pass;
  clearance of the interior interval ends above the plane of their closest facet (planes from the
  previous pass); objective sum sqrt(|v_i|^2 + eps^2);
* Hessian: ``"limited-memory"`` (L-BFGS) or ``"gauss-newton"``: the exact Hessian of the
  objective and constraints with the flow's second derivative dropped (the callback's Jacobian has
  a zero Jacobian), see the docs for the comparison.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.spatial import cKDTree

from ..dynamics import Integrator, eom, propagate
from ..geometry import local_normals

log = logging.getLogger(__name__)

HESSIANS = ("limited-memory", "gauss-newton")
#: the facet and fixed passes may take this many times the chart passes' Ipopt iterations
FINAL_ITER_FACTOR = 3
#: chart points farther than this many chart_tol off the mesh are backtracked along the chart (halving the move)
BACKTRACK_FACTOR = 4.0
BACKTRACK_STEPS = (0.5, 0.25, 0.125, 0.0625)
#: weight of the proximal term of the rescue pass (fixed nodes after a stalled facet pass), scaled variables
PROX_WEIGHT = 0.1
#: largest scaled constraint violation of such a chart pass's last iterate (1e-3 ~ a few cm of arrival)
USABLE_VIOLATION = 1e-3
#: a facet pass whose nodes' local normals turn by more than this is repeated with the new normals (nodes still
#: free in their facets) before the fixed pass, at most ``NORMAL_REPASSES`` times
NORMAL_REPASS_DEG = 5.0
NORMAL_REPASSES = 3
#: Ipopt exits after which a chart pass's last iterate is still used when it is feasible
USABLE = ("Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small", "Maximum_CpuTime_Exceeded",
          "Maximum_WallTime_Exceeded", "Restoration_Failed", "Error_In_Step_Computation")


# ---------------------------------------------------------------------------------------- arcs
class HopArcs:
    """Interval end states of H hops and their exact first derivatives (cached).

    Parameters
    ----------
    body : Body
        Field that is integrated (``body.gravity``).
    m : (H,) int
        Intervals per hop.
    rtol : float
        Propagation tolerance (mutable between solves; the cache is cleared).
    method : {"RK45", "DOP853"}

    Notes
    -----
    ``evaluate(X)`` with X (7, H) columns (r0, v0, tau) returns Y (6 + 3 (m_max - 1), H): the final
    state, then the positions at the interior interval ends (k tau / m_i, k = 1 .. m_i - 1; unused rows
    repeat the final position) and J (H, 6 + 3 (m_max - 1), 7).
    """

    def __init__(self, body, m, rtol: float = 1e-8, method: str = "RK45", stm_rtol: float = 1e-4):
        self.body = body
        self.stm_rtol = float(stm_rtol)
        self.m = np.asarray(m, dtype=int)
        self.H = len(self.m)
        self.K = int(self.m.max()) - 1
        self.rows = 6 + 3 * self.K
        self.rtol = float(rtol)
        self.method = method
        self.w = float(body.spin_rate)
        self._key = None
        self._val = None
        self._hop_cache: dict = {}
        self.n_eval = 0
        self.n_propagations = 0
        self.gravity_evaluations = 0
        self.time = 0.0
        self._h0 = np.zeros(self.H)

    def clear(self):
        self._key, self._val = None, None
        self._hop_cache.clear()

    def _accel(self, r, v):
        g = self.body.gravity.evaluate(r[None], False).acceleration[0]
        return eom.acceleration(r, v, g, self.w)

    def _hop(self, i, x):
        key = (i, x.tobytes())
        hit = self._hop_cache.get(key)
        if hit is not None:
            return hit
        m = int(self.m[i])
        tau = float(x[6])
        dt = tau / m
        y = x[:6].copy()
        P = np.eye(6)
        Y = np.empty(self.rows)
        J = np.zeros((self.rows, 7))
        ok = True
        for k in range(1, m + 1):
            tr = propagate(self.body, y[:3], y[3:], dt, stm=True, rtol=self.rtol, dense=False,
                           integrator=Integrator(method=self.method, first_step=self._h0[i] or None,
                                                 stm_rtol=max(self.stm_rtol, self.rtol)))
            self.n_propagations += 1
            self.gravity_evaluations += int(tr.gravity_evaluations)
            if not tr.success or not np.all(np.isfinite(tr.final_state)):
                ok = False
                break
            self._h0[i] = min(float(tr.last_step or 0.0), dt)
            y = tr.final_state.copy()
            P = tr.stm @ P
            f = np.concatenate([y[3:], self._accel(y[:3], y[3:])])
            self.gravity_evaluations += 1
            if k < m:
                rows = slice(6 + 3 * (k - 1), 6 + 3 * k)
                Y[rows] = y[:3]
                J[rows, :6] = P[:3]
                J[rows, 6] = (k / m) * f[:3]
        if not ok:
            raise ValueError(f"hop {i}: propagation failed from r0={x[:3].round(3).tolist()}, "
                             f"v0={x[3:6].tolist()}, tau={tau:g} s")
        Y[:6] = y
        J[:6, :6] = P
        J[:6, 6] = f
        for k in range(m, self.K + 1):  # unused interior rows: the final position (no constraint uses them)
            rows = slice(6 + 3 * (k - 1), 6 + 3 * k)
            Y[rows] = y[:3]
            J[rows] = J[:3]
        if len(self._hop_cache) > 8 * self.H:
            self._hop_cache.clear()
        self._hop_cache[key] = (Y, J)
        return Y, J

    def evaluate(self, X: np.ndarray):
        X = np.ascontiguousarray(X, dtype=float)
        key = X.tobytes()
        if key == self._key:
            return self._val
        if not np.all(np.isfinite(X)):
            raise ValueError("non-finite launch state or time of flight in the shooting callback")
        t0 = time.perf_counter()
        Y = np.empty((self.rows, self.H))
        J = np.empty((self.H, self.rows, 7))
        for i in range(self.H):
            Y[:, i], J[i] = self._hop(i, X[:, i].copy())
        self.n_eval += 1
        self.time += time.perf_counter() - t0
        self._key, self._val = key, (Y, J)
        return Y, J


def arcs_function(arcs: HopArcs, hessian: str):
    """CasADi callback X (7, H) -> Y (rows, H) with the exact block-diagonal Jacobian.

    ``hessian="gauss-newton"``: the Jacobian callback has an all-zero Jacobian (the flow's second
    derivative is dropped from the Lagrangian's Hessian); ``"limited-memory"``: no second derivative.
    Returns (function, keep) - keep holds the Python callbacks alive.
    """
    import casadi as ca

    from .refine import _callback_classes

    Fixed, Named = _callback_classes()
    H, rows = arcs.H, arcs.rows
    keep: list = []
    r_idx = (np.arange(H)[:, None, None] * rows + np.arange(rows)[None, :, None]) * np.ones((1, 1, 7), int)
    c_idx = (np.arange(H)[:, None, None] * 7 + np.arange(7)[None, None, :]) * np.ones((1, rows, 1), int)
    # CasADi sparsity from triplets: column-major order of the nonzeros
    order = np.lexsort((r_idx.reshape(-1), c_idx.reshape(-1)))
    sp_j = ca.Sparsity.triplet(rows * H, 7 * H, r_idx.reshape(-1)[order].tolist(), c_idx.reshape(-1)[order].tolist())
    sp_in = [ca.Sparsity.dense(7, H)]
    sp_out = [ca.Sparsity.dense(rows, H)]

    def unpack(arg):
        return np.asarray(arg[0]).reshape(7, H, order="F")

    zero_jac = None
    if hessian == "gauss-newton":
        def zero_jac(name, inames, onames, opts):
            ins = [ca.MX.sym(n, s) for n, s in zip(inames, [sp_in[0], ca.Sparsity(rows, H), sp_j], strict=False)]
            outs = [ca.MX(ca.Sparsity(sp_j.numel(), ins[k].numel())) for k in range(len(onames))]
            return ca.Function(name, ins, outs, inames, onames)

    class Jac(Named):
        def eval(self, arg):
            _, J = arcs.evaluate(unpack(arg))
            return [ca.DM(sp_j, J.reshape(-1)[order])]

    class Arcs(Named):
        def eval(self, arg):
            Y, _ = arcs.evaluate(unpack(arg))
            return [ca.DM(Y)]

    def jacobian(name, inames, onames, opts):
        if zero_jac is None:
            return Jac(name, opts, keep, sp_in + [ca.Sparsity(rows, H)], [sp_j], inames, onames)
        opts = {k: v for k, v in opts.items() if k != "enable_fd"}
        return _JacWithZero(name, opts, keep, sp_in + [ca.Sparsity(rows, H)], [sp_j], inames, onames, zero_jac,
                            Jac)

    fn = Arcs("hop_arcs", {}, keep, sp_in, sp_out, ["x"], ["y"], jacobian)
    return fn, keep


def _JacWithZero(name, opts, keep, sp_in, sp_out, inames, onames, zero_jac, base):
    """The Jacobian callback whose own Jacobian is the zero function (Gauss-Newton Hessian)."""

    class JZ(base):
        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            return zero_jac(name, inames, onames, opts)

    return JZ(name, opts, keep, sp_in, sp_out, inames, onames)


# ---------------------------------------------------------------------------------------- charts
def _vertex_tree(body):
    tree = getattr(body, "_refine_vertex_tree", None)
    if tree is None:
        tree = cKDTree(np.asarray(body.mesh.vertices))
        try:
            body._refine_vertex_tree = tree
        except AttributeError:  # pragma: no cover - slotted body
            pass
    return tree


def _basis(n):
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = a - (a @ n) * n
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def chart(body, p, facet, n, radius):
    """Chart parameters (17,) of the surface about mesh point ``p`` on ``facet``.

    z = g . (x, y) + c . (x^2, x y, y^2) in the frame (t1, t2, n) at p, g from the facet's plane (the chart
    is exact inside the facet), c fitted by least squares to the mesh vertices within ``radius``.
    Layout: p (3), t1 (3), t2 (3), n (3), g (2), c (3).
    """
    t1, t2 = _basis(n)
    nf = np.asarray(body.mesh.face_normals[facet])
    den = float(nf @ n)
    if den < 0.2:  # facet steeper than ~78 deg to the chart normal: use the facet normal as chart normal
        n = nf
        t1, t2 = _basis(n)
        den = 1.0
    g = np.array([-(nf @ t1) / den, -(nf @ t2) / den])
    c = np.zeros(3)
    idx = _vertex_tree(body).query_ball_point(p, radius)
    if len(idx) >= 6:
        d = np.asarray(body.mesh.vertices)[idx] - p
        x, y, z = d @ t1, d @ t2, d @ n
        A = np.column_stack([x * x, x * y, y * y])
        rhs = z - g[0] * x - g[1] * y
        ridge = 1e-3 * max(float((A * A).sum()) / len(idx), 1e-300)
        c = np.linalg.solve(A.T @ A + ridge * np.eye(3), A.T @ rhs)
    return np.concatenate([p, t1, t2, n, g, c])


def chart_point(ch, a, b):
    """Point (3,) of chart ``ch`` at coordinates (a, b) [m] (NumPy or CasADi)."""
    p, t1, t2, n = ch[0:3], ch[3:6], ch[6:9], ch[9:12]
    g, c = ch[12:14], ch[14:17]
    h = g[0] * a + g[1] * b + c[0] * a * a + c[1] * a * b + c[2] * b * b
    return p + a * t1 + b * t2 + h * n


# ---------------------------------------------------------------------------------------- options
@dataclass(frozen=True)
class NLPOptions:
    """What the shooting NLP imposes and how Ipopt solves it (:class:`ShootingNLP`).

    Attributes
    ----------
    max_cone_deg : float [deg]
        Launch and landing cone half-angle.
    escape : bool or {"paper", "rotating"}
        Impose |v|^2 <= 2 U at the launch node (True or "paper"), or |v + w x r|^2 <= 2 U ("rotating").
    max_hop : float or None [m]
        Chord bound (None: no chord constraint).
    clearance_min : float [m]
        Height of the interior interval ends above their clearance planes.
    objective : {"sum_speed", "sum_speed_squared"}
    eps : float [m/s]
        Smoothing of |v| in the objective and the cones.
    hessian : {"limited-memory", "gauss-newton"}
        Hessian of the chart passes.
    final_hessian : {"limited-memory", "gauss-newton"}
        Hessian of the final (facet, fixed-node) passes. L-BFGS by default: with the flow's second derivative
        dropped, the facet pass's iterates cycle along the continuity constraints (Figure 6, seed 1: 279 + 74
        iterations for the facet and fixed passes; L-BFGS, which learns that curvature, 30 + 12 to the same
        total dv, docs/refinement.md).
    rtol : float
        Propagation tolerance of the chart passes.
    method : {"RK45", "DOP853"}
    ipopt_options : dict or None
        Extra Ipopt options.
    max_iter : int
        Ipopt iterations of a chart pass (final passes: ``FINAL_ITER_FACTOR`` times).
    """

    max_cone_deg: float = 45.0
    escape: bool | str = True
    max_hop: float | None = None
    clearance_min: float = 0.0
    objective: str = "sum_speed"
    eps: float = 0.0
    hessian: str = "gauss-newton"
    final_hessian: str = "limited-memory"
    rtol: float = 1e-8
    method: str = "RK45"
    ipopt_options: dict | None = None
    max_iter: int = 100


@dataclass(frozen=True)
class PassOptions(NLPOptions):
    """:func:`solve_passes`' options: the NLP's (:class:`NLPOptions`) and those of the passes.

    Attributes
    ----------
    tlo, thi : (H,) float [s] or None
        Bounds on the times of flight (None: unbounded).
    m : (H,) int or None
        Shooting intervals per hop (None: one each).
    final_rtol : float
        Propagation tolerance of the final passes.
    max_outer : int
        Chart passes at most.
    surface_tol : float [m]
        Surface tolerance of the returned nodes (sets the default ``chart_tol``).
    node_step : float or None [m]
        First trust box of a free node (None: a quarter of the median seed chord).
    move_tol : float [m]
        The chart passes end when no node moves more than this.
    pass_rtol : float
        ... or when the objective changes by less than this (relative).
    progress : bool
        tqdm bar over the passes.
    chart_tol : float or None [m]
        Projection residual above which a node's box shrinks (None: max(surface_tol, 2 % of the normal radius)).
    final_retries : int
        Chart-pass retries with more chord margin after a failed final pass.
    backtrack : bool
        Chart points far off the mesh move back along their chart (``refine_ipopt``'s second attempt).
    rescue : bool
        A stalled facet pass ends with fixed-node passes (proximal, then fixed tofs).
    normal_slope_step : float
        Chart passes: the cone normals change with the chart coordinates to first order, n(a, b) = n + a dn/da +
        b dn/db (normalised), the slopes by central differences of the local normals over this many normal radii
        (0: normals constant within a pass, as before session 7).
    """

    tlo: np.ndarray | None = None
    thi: np.ndarray | None = None
    m: np.ndarray | None = None
    final_rtol: float = 1e-9
    max_outer: int = 3
    surface_tol: float = 1e-3
    node_step: float | None = None
    move_tol: float = 0.01
    pass_rtol: float = 1e-5
    progress: bool = False
    chart_tol: float | None = None
    final_retries: int = 2
    backtrack: bool = False
    rescue: bool = True
    normal_slope_step: float = 0.5

    def nlp(self) -> NLPOptions:
        """The NLP's part of these options."""
        return NLPOptions(**{f.name: getattr(self, f.name) for f in fields(NLPOptions)})


def _options(cls, options, keywords, where):
    """``options`` (an instance of ``cls`` or None) updated by ``keywords`` (its field names, the old spelling)."""
    if options is not None and not isinstance(options, cls):
        raise TypeError(f"{where}: options must be a {cls.__name__} or None, got {type(options).__name__}")
    names = {f.name for f in fields(cls)}
    bad = sorted(set(keywords) - names)
    if bad:
        raise TypeError(f"{where}: unknown keyword(s) {bad}; use {cls.__name__}'s fields {sorted(names)}")
    base = options if options is not None else cls()
    return replace(base, **keywords) if keywords else base


# ---------------------------------------------------------------------------------------- the NLP
class ShootingNLP:
    """One CasADi/Ipopt NLP for a path; charts, normals, planes and bounds are parameters.

    Built once per refinement and solved once per pass (warm-started).

    Parameters
    ----------
    body : Body
        Field that is integrated.
    H : int
        Number of hops.
    m : (H,) int
        Shooting intervals per hop.
    fixed : (H+1,) bool
        Nodes that do not move.
    Vs : float [m/s]
        Speed scale (the circular speed).
    tof_scale : (H,) float [s]
        Time-of-flight scale (the seed's).
    options : NLPOptions, optional
        Constraints and Ipopt settings; ``keywords`` (its field names, the old spelling) replace single fields.
    chord_margin : float [m]
        Kept for the old call; unused.
    """

    def __init__(self, body, H, m, fixed, *, Vs, tof_scale, options: NLPOptions | None = None,
                 chord_margin: float = 0.0, **keywords):
        import casadi as ca

        o = _options(NLPOptions, options, keywords, "ShootingNLP")
        self.ca, self.options = ca, o
        self.H, self.m, self.fixed = H, np.asarray(m, int), np.asarray(fixed, bool)
        self.arcs = HopArcs(body, m, rtol=o.rtol, method=o.method)
        self.F, self._keep = arcs_function(self.arcs, o.hessian)
        self.K = self.arcs.K
        self.Vs, self.ts = float(Vs), np.asarray(tof_scale, float)
        x, V, T, AB = self._variables()
        p, par = self._parameters()
        nodes, tri, ab = self._nodes(AB, par)
        Y = self.F(ca.vertcat(ca.horzcat(*nodes[:-1]), V, T))
        g = self._constraints(V, Y, nodes, tri, ab, par)
        self._solvers(x, p, self._objective(V), g)
        self.nodes_fn = ca.Function("nodes", [x, p], [ca.horzcat(*nodes)])
        self.Y_fn = ca.Function("arcs", [x, p], [Y])
        self.chord_margin = float(chord_margin)

    def _variables(self):
        """x (scaled speeds, tofs, chart coordinates) and V (3, H) [m/s], T (1, H) [s], AB (2, H + 1)."""
        ca, H = self.ca, self.H
        self.nx = nx = 3 * H + H + 2 * (H + 1)
        x = ca.MX.sym("x", nx)
        V = ca.reshape(x[:3 * H], 3, H) * self.Vs
        T = x[3 * H:4 * H].T * ca.DM(self.ts[None])
        AB = ca.reshape(x[4 * H:], 2, H + 1)
        return x, V, T, AB

    def _parameters(self):
        """p: charts (17 per node), node step scales (1), cone normals (3 per node), 2U per hop, clearance planes
        (6 per interior point), chord bound per hop, in-facet constraints (9 per node); and its named parts."""
        ca, H, K = self.ca, self.H, self.K
        n_ch = 17 * (H + 1)
        self.np_ = n_p = n_ch + (H + 1) + 3 * (H + 1) + H + 6 * H * max(K, 1) + H + 9 * (H + 1) + 6 * (H + 1)
        p = ca.MX.sym("p", n_p)
        o = 0
        par = {}
        par["CH"] = ca.reshape(p[o:o + n_ch], 17, H + 1)
        o += n_ch
        par["STEP"] = p[o:o + H + 1].T
        o += H + 1
        par["NN"] = ca.reshape(p[o:o + 3 * (H + 1)], 3, H + 1)
        o += 3 * (H + 1)
        par["U2"] = p[o:o + H].T
        o += H
        par["PL"] = ca.reshape(p[o:o + 6 * H * max(K, 1)], 6, H * max(K, 1))
        o += 6 * H * max(K, 1)
        par["MH"] = p[o:o + H]
        o += H
        par["TRI"] = ca.reshape(p[o:o + 9 * (H + 1)], 9, H + 1)
        o += 9 * (H + 1)
        par["DN"] = ca.reshape(p[o:o + 6 * (H + 1)], 6, H + 1)
        return p, par

    def _nodes(self, AB, par):
        """Node positions (chart points), the in-facet expressions of the free nodes, chart coordinates [m]."""
        CH, STEP, TRI = par["CH"], par["STEP"], par["TRI"]
        nodes, tri, ab = [], [], []
        for j in range(self.H + 1):
            ch = CH[:, j]
            a, b = STEP[j] * AB[0, j], STEP[j] * AB[1, j]
            ab.append((a, b))
            nodes.append(chart_point(ch, a, b))
            if not self.fixed[j]:
                for k in range(3):
                    tri.append(TRI[3 * k, j] * a + TRI[3 * k + 1, j] * b - TRI[3 * k + 2, j])
        return nodes, tri, ab

    def _constraints(self, V, Y, nodes, tri, ab, par):
        """g with its bounds, names and hops (self.lbg, ubg, g_names, g_hops, chord_hops, clear_idx)."""
        ca, H, K, Vs, o = self.ca, self.H, self.K, self.Vs, self.options
        NN, U2, PL, MH = par["NN"], par["U2"], par["PL"], par["MH"]
        cth = float(np.cos(np.deg2rad(o.max_cone_deg)))
        g, lbg, ubg, names = [], [], [], []

        g_hops: list = []

        def add(expr, lo, hi, name, hops):
            g.append(expr)
            k = expr.numel()
            lbg.extend([lo] * k)
            ubg.extend([hi] * k)
            names.extend([name] * k)
            g_hops.extend(hops)

        e2 = (o.eps / Vs) ** 2
        # arrival in units of Vs * tau_seed (its Jacobian in the scaled speeds is O(1)); 1e-6 ~ 0.1 mm here
        arr = ca.horzcat(*[(Y[:3, i] - nodes[i + 1]) / float(Vs * self.ts[i]) for i in range(H)])
        add(ca.vec(arr), 0.0, 0.0, "arrival", np.repeat(np.arange(H), 3).tolist())
        # cone normals: the local normal at the pass's node plus its first-order change with the chart coordinates
        DN = par["DN"]
        nrm = []
        for j in range(H + 1):
            a, b = ab[j]
            nj = NN[:, j] + DN[:3, j] * a + DN[3:, j] * b
            nrm.append(nj / ca.sqrt(ca.dot(nj, nj)))
        lc, dc = [], []
        for i in range(H):
            v = V[:, i] / Vs
            lc.append(ca.dot(v, nrm[i]) - cth * ca.sqrt(ca.dot(v, v) + e2))
            vf = -Y[3:6, i] / Vs
            dc.append(ca.dot(vf, nrm[i + 1]) - cth * ca.sqrt(ca.dot(vf, vf) + e2))
        add(ca.vertcat(*lc), 0.0, ca.inf, "launch_cone", list(range(H)))
        add(ca.vertcat(*dc), 0.0, ca.inf, "landing_cone", list(range(H)))
        if o.escape:
            # "rotating": the inertial launch velocity V_i + w x P_i (P_i the launch node, w the spin)
            w = ca.DM(np.asarray(self.arcs.body.omega, float))
            Vi = [V[:, i] + ca.cross(w, nodes[i]) if o.escape == "rotating" else V[:, i] for i in range(H)]
            add(ca.vertcat(*[(U2[i] - ca.dot(Vi[i], Vi[i])) / Vs**2 for i in range(H)]), 0.0, ca.inf, "escape",
                list(range(H)))
        self.chord_hops = []
        if o.max_hop is not None:
            self.chord_hops = [i for i in range(H) if not (self.fixed[i] and self.fixed[i + 1])]
            if self.chord_hops:
                add(ca.vertcat(*[(ca.sumsqr(nodes[i + 1] - nodes[i]) - MH[i]**2) / MH[i]**2 for i in self.chord_hops]),
                    -ca.inf, 0.0, "max_hop", self.chord_hops)
        self.clear_idx = []
        if K > 0:
            hc = []
            for i in range(H):
                for k in range(int(self.m[i]) - 1):
                    c = i * K + k
                    rk = Y[6 + 3 * k:9 + 3 * k, i]
                    hc.append(ca.dot(rk - PL[:3, c], PL[3:, c]) - o.clearance_min)
                    self.clear_idx.append((i, k, c))
            if hc:
                add(ca.vertcat(*hc), 0.0, ca.inf, "clearance", [i for i, _, _ in self.clear_idx])
        if tri:  # final pass: each free node inside its facet (chart = the facet's plane), else inactive
            add(ca.vertcat(*tri), -ca.inf, 0.0, "facet",
                [j for j in range(H + 1) if not self.fixed[j] for _ in range(3)])
        self.g_names = np.array(names)
        self.g_hops = np.array(g_hops, dtype=int)
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        return ca.vertcat(*g)

    def _objective(self, V):
        ca = self.ca
        e2 = (self.options.eps / self.Vs) ** 2
        sp2 = ca.sum1((V / self.Vs) ** 2)
        return ca.sum2(ca.sqrt(sp2 + e2)) if self.options.objective == "sum_speed" else ca.sum2(sp2)

    def _solvers(self, x, p, J, g):
        """Ipopt for the chart passes (``solver``) and the final ones (``solver_final``, more iterations)."""
        ca, o = self.ca, self.options
        def hess(kind):
            if kind == "limited-memory":
                return {"hessian_approximation": "limited-memory", "limited_memory_max_history": 25}
            return {"hessian_approximation": "exact"}

        base = {"print_level": 0, "tol": 1e-7, "constr_viol_tol": 1e-7, "acceptable_tol": 1e-2,
                "acceptable_constr_viol_tol": 1e-5, "acceptable_obj_change_tol": 1e-6, "acceptable_iter": 3,
                "max_iter": int(o.max_iter), "mu_strategy": "adaptive", "nlp_scaling_method": "gradient-based",
                "sb": "yes"}
        user = o.ipopt_options or {}
        opts = {**base, **hess(o.hessian), **user}
        prob = {"x": x, "p": p, "f": J, "g": g}
        self.solver = ca.nlpsol("refine_shooting", "ipopt", prob,
                                {"ipopt": opts, "print_time": False, "error_on_fail": False})
        # the facet and fixed passes decide what is returned: FINAL_ITER_FACTOR times the iterations, their
        # own Hessian (user Ipopt options still win)
        opts_final = {**base, **hess(o.final_hessian), **user, "max_iter": int(FINAL_ITER_FACTOR * opts["max_iter"])}
        self.solver_final = ca.nlpsol("refine_shooting_final", "ipopt", prob,
                                      {"ipopt": opts_final, "print_time": False, "error_on_fail": False})
        self._prob, self._opts, self._solver_prox = prob, opts, None

    def solver_prox(self):
        """The final solver with a proximal term rho |x - x_ref|^2 (scaled variables); parameters (p, x_ref, rho).

        Built on first use (rescue passes only), so the other solvers' problems are unchanged.
        """
        if self._solver_prox is None:
            ca = self.ca
            x, p = self._prob["x"], self._prob["p"]
            xr = ca.MX.sym("x_ref", self.nx)
            rho = ca.MX.sym("rho")
            prob = dict(self._prob, p=ca.vertcat(p, xr, rho), f=self._prob["f"] + rho * ca.sumsqr(x - xr))
            opts = dict(self._opts, max_iter=int(FINAL_ITER_FACTOR * self._opts["max_iter"]))
            self._solver_prox = ca.nlpsol("refine_shooting_prox", "ipopt", prob,
                                          {"ipopt": opts, "print_time": False, "error_on_fail": False})
        return self._solver_prox

    def pack_p(self, charts, steps, normals, U2, planes, max_hop, tri=None, dnormals=None):
        K = max(self.K, 1)
        dn = np.zeros((self.H + 1, 6)) if dnormals is None else np.asarray(dnormals, float).reshape(self.H + 1, 6)
        if tri is None:
            tri = np.tile([0.0, 0.0, 1.0], (self.H + 1, 3))
        pl = np.zeros((6, self.H * K))
        pl[5] = 1.0
        if planes is not None:
            pl[:, :planes.shape[1]] = planes
        mh = np.ones(self.H) if max_hop is None else np.broadcast_to(np.asarray(max_hop, float), (self.H,))
        return np.concatenate([np.asarray(charts).reshape(-1), np.asarray(steps, float),
                               np.asarray(normals).reshape(-1), np.asarray(U2, float), pl.T.reshape(-1), mh,
                               np.asarray(tri, float).reshape(-1), dn.reshape(-1)])

    def pack_x(self, V, T, AB):
        return np.concatenate([(np.asarray(V) / self.Vs).reshape(-1), np.asarray(T) / self.ts,
                               np.asarray(AB).reshape(-1)])

    def unpack_x(self, x):
        H = self.H
        V = x[:3 * H].reshape(H, 3) * self.Vs
        T = x[3 * H:4 * H] * self.ts
        AB = x[4 * H:].reshape(H + 1, 2)
        return V, T, AB


def _interior_planes(body, Ys, nlp):
    """Clearance planes (6, H K) from the interior interval ends of arcs Ys (rows, H)."""
    K = nlp.K
    if K == 0 or not nlp.clear_idx:
        return None
    pts = np.array([Ys[6 + 3 * k:9 + 3 * k, i] for i, k, _ in nlp.clear_idx])
    q, _, f = body.surface.closest(pts)
    n = np.asarray(body.mesh.face_normals)[f]
    pl = np.zeros((6, nlp.H * K))
    pl[5] = 1.0
    for (_, _, c), qq, nn in zip(nlp.clear_idx, q, n, strict=True):
        pl[:3, c], pl[3:, c] = qq, nn
    return pl


def facet_chart(body, p, facet):
    """Chart (17,) of the plane of ``facet`` at ``p`` and its in-triangle constraints (9,): rows (e1, e2, d),
    e . (a, b) <= d for each edge."""
    nf = np.asarray(body.mesh.face_normals[facet])
    t1, t2 = _basis(nf)
    ch = np.concatenate([p, t1, t2, nf, np.zeros(5)])
    tri = np.asarray(body.mesh.triangles[facet]) - p
    xy = np.column_stack([tri @ t1, tri @ t2])
    out = np.zeros(9)
    for k in range(3):
        a, b, c = xy[k], xy[(k + 1) % 3], xy[(k + 2) % 3]
        e = np.array([b[1] - a[1], a[0] - b[0]])
        if e @ (c - a) > 0:
            e = -e
        e /= max(np.linalg.norm(e), 1e-300)
        out[3 * k:3 * k + 3] = [e[0], e[1], max(float(e @ a), 0.0)]
    return ch, out, float(np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1).max())


def _shorten_chords(body, P, facet, fixed, max_hop, rel=4e-6):
    """Move free nodes inside their facets so that every chord is <= max_hop (1 - rel); returns the moves made.

    For a chord over the bound, one free end steps towards the other end along its facet's plane by the excess
    (plus the margin); a step that would leave the facet is not taken (the chord check then reports it).
    """
    if max_hop is None:
        return 0
    bound = float(max_hop) * (1 - rel)
    tri_all = np.asarray(body.mesh.triangles)
    nf_all = np.asarray(body.mesh.face_normals)
    n_moves = 0
    for _ in range(4):
        long_ = np.nonzero(np.linalg.norm(np.diff(P, axis=0), axis=1) > bound)[0]
        if not len(long_):
            break
        for i in long_:
            c = float(np.linalg.norm(P[i + 1] - P[i]))
            if c <= bound:
                continue
            for j, o in ((i + 1, i), (i, i + 1)):
                if fixed[j]:
                    continue
                n = nf_all[int(facet[j])]
                d = P[o] - P[j]
                u = d - (d @ n) * n
                cos_ = float(np.linalg.norm(u)) / max(c, 1e-300)
                if cos_ < 0.2:
                    continue
                u /= np.linalg.norm(u)
                q = P[j] + ((c - bound) / cos_ + 1e-6 * float(max_hop)) * u
                a, b, cc = tri_all[int(facet[j])]
                # barycentric coordinates of q in its facet (q is in the facet's plane)
                m = np.column_stack([b - a, cc - a])
                w = np.linalg.lstsq(m, q - a, rcond=None)[0]
                if w.min() >= -1e-9 and w.sum() <= 1 + 1e-9:
                    P[j] = q
                    n_moves += 1
                    break
    return n_moves


def normal_slopes(body, points, t1, t2, step):
    """Slopes of the local cone normals along two tangent directions, by central differences.

    Parameters
    ----------
    body : Body
        Mesh and ``normal_radius`` of :func:`~hopopt.geometry.local_normals`.
    points : (n, 3) float [m]
        Points on the mesh.
    t1, t2 : (n, 3) float
        Unit tangent directions at the points.
    step : float [m]
        Half-width of the differences. The local normal is piecewise constant at the facet scale, so a step of
        a fraction of the normal radius gives the slope of the terrain rather than of one facet.

    Returns
    -------
    (n, 6) float [1/m]
        d n / d t1 (columns 0-2) and d n / d t2 (columns 3-5).
    """
    P = np.asarray(points, float).reshape(-1, 3)
    t1, t2 = np.asarray(t1, float).reshape(-1, 3), np.asarray(t2, float).reshape(-1, 3)
    h = float(step)
    if not h > 0:
        raise ValueError(f"step must be > 0 [m], got {step!r}")
    pts = np.concatenate([P + h * t1, P - h * t1, P + h * t2, P - h * t2])
    nn = local_normals(body.surface, pts, body.normal_radius).reshape(4, len(P), 3)
    return np.hstack([(nn[0] - nn[1]) / (2 * h), (nn[2] - nn[3]) / (2 * h)])


def solve_passes(body, path, options: PassOptions | None = None, **keywords):
    """Chart passes, then the final pass with every free node inside its facet. Returns a dict.

    Parameters
    ----------
    body : Body
        Field and mesh of the refinement.
    path : refine's prepared path
        Seed nodes, tofs, launches, facets, normals and the fixed-node mask.
    options : PassOptions, optional
        Default ``PassOptions()``; ``keywords`` (its field names: ``max_cone_deg=``, ``tlo=``, ``backtrack=``, ...,
        the call's old spelling) replace single fields.

    Notes
    -----
    ``backtrack``: a node whose chart point lands more than ``BACKTRACK_FACTOR`` chart_tol off the mesh moves
    back along its chart instead of being projected (``refine_ipopt``'s second attempt).
    """
    return _Passes(body, path, _options(PassOptions, options, keywords, "solve_passes")).run()


class _Passes:
    """State of :func:`solve_passes` between its named stages (set up, pack a pass, solve, after a pass)."""

    def __init__(self, body, path, o: PassOptions):
        self.body, self.path, self.o = body, path, o
        H = self.H = len(path.tofs)
        self.Vs = float(np.sqrt(body.gm / body.radius))
        self.fixed = fixed = path.fixed
        self.free = np.nonzero(~fixed)[0]
        self.chart_tol = max(o.surface_tol, 0.02 * body.normal_radius) if o.chart_tol is None else o.chart_tol
        t_build = time.perf_counter()
        self.nlp = nlp = ShootingNLP(body, H, o.m, fixed, Vs=self.Vs, tof_scale=path.tofs.copy(), options=o.nlp(),
                                     chord_margin=0.0)
        self.build_time = time.perf_counter() - t_build
        self.P = P = path.nodes.copy()
        self.facet = path.facets.copy()
        self.Nn = path.normals.copy()
        self.V0 = V0 = path.v0s.copy()
        self.tau = tau = np.clip(path.tofs.copy(), o.tlo, o.thi)
        chord0 = np.linalg.norm(np.diff(P, axis=0), axis=1)
        step0 = 0.25 * float(np.median(chord0)) if o.node_step is None else float(o.node_step)
        self.step0 = step0 = max(step0, 1e-3)
        self.steps = np.where(fixed, 1.0, step0)
        self.max_step = 4 * step0
        self.mh_final = None if o.max_hop is None else float(o.max_hop) * (1 - 2e-6)
        self.margin = np.zeros(H)  # extra chord margin per hop after a failed final pass
        X0 = np.vstack([P[:-1].T, V0.T, tau[None]])
        self.Ys, _ = nlp.arcs.evaluate(X0)
        self.planes = _interior_planes(body, self.Ys, nlp)
        self.passes, self.total_iter = [], 0
        self.obj_val = float("nan")
        self.max_outer = o.max_outer
        self.bar = None
        if o.progress:
            from tqdm.auto import tqdm
            self.bar = tqdm(total=self.max_outer + 1, desc="refine", unit="pass", leave=False)
        # speeds: components within twice the largest seed or escape speed; tof: a factor tof_box per pass
        vmax = 2.0 * max(float(np.linalg.norm(V0, axis=1).max()),
                         float(np.sqrt(np.max(2.0 * np.asarray(body.potential(P), float)))))
        self.vbox = np.full(3 * H, vmax / self.Vs)
        self.tof_box = 2.0
        self.converged, self.final_g, self.final_ok, self.retries = False, None, False, 0
        self.fixed_stage = False  # the last solve: every node fixed, normals of the returned nodes
        self.rescue_stage = 0  # 1: fixed nodes after a stalled facet pass; 2: fixed nodes and times of flight
        self.tau_fix = self.V_fix = None
        self.normal_repasses = 0  # facet passes repeated with the normals of their returned nodes
        self.facet_state = None  # the last converged facet pass (nodes, facets, launches, tofs, arcs)
        self.state_fixed_failed = False  # ... whose fixed pass failed
        self.slopes_used = False  # the current chart pass models the normals' change with the nodes
        self.slopes_skip = False  # ... the next one does not (the retry of a pass that failed with it)
        self.outer = 0

    def _u2_at(self, P):
        H = self.H
        return 2.0 * np.asarray(self.body.potential(P[:-1]), float).reshape(H) if self.o.escape else np.zeros(H)

    def _fixed_chart(self, charts, j):
        charts[j, :3] = self.P[j]
        charts[j, 3:12] = np.eye(3).reshape(-1)

    def _final_params(self):
        """Parameters and chart-coordinate bounds of a final pass (facet planes; fixed nodes when fixed_stage)."""
        H, nlp, P = self.H, self.nlp, self.P
        nlp.arcs.rtol = self.o.final_rtol
        nlp.arcs.clear()
        charts = np.zeros((H + 1, 17))
        tri = np.tile([0.0, 0.0, 1.0], (H + 1, 3))
        fsteps = np.ones(H + 1)
        for j in range(H + 1):
            if self.fixed[j]:
                self._fixed_chart(charts, j)
            else:
                charts[j], tri[j], fsteps[j] = facet_chart(self.body, P[j], int(self.facet[j]))
        # chord: the nodes are on the mesh, only the integration round-off is left as margin
        mh = None if self.mh_final is None else self.mh_final
        if self.fixed_stage and mh is not None:
            mh = 1e3 * mh  # the chords are constants now (checked at the returned nodes); no bound to violate
        pv = nlp.pack_p(charts, fsteps, self.Nn, self._u2_at(P), self.planes, mh, tri)
        ab_b = np.where(self.fixed[:, None] | self.fixed_stage, 0.0, 1.0) * np.ones((H + 1, 2))
        return charts, pv, ab_b

    def _chart_params(self):
        """Parameters and chart-coordinate bounds of a chart pass (local surface fits, trust boxes)."""
        H, nlp, P, o = self.H, self.nlp, self.P, self.o
        charts = np.zeros((H + 1, 17))
        for j in range(H + 1):
            if self.fixed[j]:
                self._fixed_chart(charts, j)
            else:
                radius = max(2.0 * self.steps[j], 3.0 * self.body.normal_radius)
                charts[j] = chart(self.body, P[j], int(self.facet[j]), self.Nn[j], radius)
        mh = None
        if o.max_hop is not None:
            # chart passes keep 2 chart_tol of margin for the projection, but never below a chord the path
            # already has (a seed on the bound would start infeasible)
            cur = np.linalg.norm(np.diff(P, axis=0), axis=1)
            mh = np.minimum(float(o.max_hop) * (1 - 2e-6),
                            np.maximum(float(o.max_hop) - 2.0 * self.chart_tol - self.margin, cur))
        pv = nlp.pack_p(charts, self.steps, self.Nn, self._u2_at(P), self.planes, mh,
                        dnormals=self._normal_slopes(charts))
        ab_b = np.where(self.fixed[:, None], 0.0, 1.0) * np.ones((H + 1, 2))
        return charts, pv, ab_b

    def _normal_slopes(self, charts):
        """(H+1, 6) slopes of the cone normals of a chart pass (:func:`normal_slopes`; zero for fixed nodes, user
        normals and ``normal_slope_step=0``)."""
        dn = np.zeros((self.H + 1, 6))
        free = self.free
        self.slopes_used = False
        skip, self.slopes_skip = self.slopes_skip, False
        if not self.o.normal_slope_step or skip or self.path.user_normals or not len(free):
            return dn
        self.slopes_used = True
        dn[free] = normal_slopes(self.body, self.P[free], charts[free, 3:6], charts[free, 6:9],
                                 float(self.o.normal_slope_step) * self.body.normal_radius)
        return dn

    def _solve(self, final, pv, ab_b):
        """One Ipopt solve; returns (solution or None, converged?, the pass's record)."""
        H, nlp, o, tau = self.H, self.nlp, self.o, self.tau
        lo_t = np.maximum(o.tlo, tau / self.tof_box) / nlp.ts
        hi_t = np.minimum(o.thi, tau * self.tof_box) / nlp.ts
        if final and self.rescue_stage == 2:
            lo_t = hi_t = tau / nlp.ts
        lbx = np.concatenate([-self.vbox, lo_t, -ab_b.reshape(-1)])
        ubx = np.concatenate([self.vbox, hi_t, ab_b.reshape(-1)])
        x0 = nlp.pack_x(self.V0, tau, np.zeros((H + 1, 2)))
        a = nlp.arcs
        n_ev0, n_pr0, ge0, at0 = a.n_eval, a.n_propagations, a.gravity_evaluations, a.time
        ts = time.perf_counter()
        err = None
        try:
            if final and self.rescue_stage == 1:
                solver = nlp.solver_prox()
                pv_s = np.concatenate([pv, x0, [PROX_WEIGHT]])
            else:
                solver = nlp.solver_final if final else nlp.solver
                pv_s = pv
            sol = solver(x0=x0, p=pv_s, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        except (RuntimeError, ValueError) as exc:  # a propagation failed inside the callback
            sol, err = None, str(exc)
        st = solver.stats()
        wall = time.perf_counter() - ts
        status = str(st.get("return_status", "unknown")) if err is None else f"exception: {err}"
        it = int(st.get("iter_count", 0))
        self.total_iter += it
        stage = (("fixed_tof" if self.rescue_stage == 2 else "fixed" if self.fixed_stage else "facet") if final
                 else "chart")
        rec = {"pass": self.outer, "final": final, "stage": stage,
               "status": status, "iterations": it, "wall_time": wall,
               "callback_time": a.time - at0, "arc_evaluations": a.n_eval - n_ev0,
               "propagations": a.n_propagations - n_pr0,
               "gravity_evaluations": a.gravity_evaluations - ge0,
               "n_f": int(st.get("n_call_nlp_f", 0)), "n_g": int(st.get("n_call_nlp_g", 0)),
               "n_jac_g": int(st.get("n_call_nlp_jac_g", 0)), "n_hess": int(st.get("n_call_nlp_hess_l", 0))}
        self.passes.append(rec)
        self.outer += 1
        ok = sol is not None and status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        if sol is not None and not ok:
            # the largest scaled constraint violation of the last iterate, and which constraint it is
            gv = np.asarray(sol["g"]).reshape(-1)
            ex = np.maximum(nlp.lbg - gv, gv - nlp.ubg)
            viol = float(np.max(ex, initial=0.0))
            rec["constraint_violation"] = viol
            if len(ex):
                k = int(np.argmax(ex))
                rec["worst_constraint"] = f"{nlp.g_names[k]} (hop/node {int(nlp.g_hops[k])})"
            # a chart pass only has to bring the nodes closer: its last iterate is used when it is feasible
            if not final and status in USABLE:
                ok = viol < USABLE_VIOLATION
        return sol, ok, rec

    def run(self):
        nlp = self.nlp
        while True:
            final = self.outer >= self.max_outer or self.converged
            charts, pv, ab_b = self._final_params() if final else self._chart_params()
            sol, ok, rec = self._solve(final, pv, ab_b)
            if self.bar is not None:
                self.bar.update(1)
            if not final and not ok and self.slopes_used:
                # the pass failed with the normals' first-order model (extrapolated over a large trust box it can
                # tilt a far node's cone out of reach): this pass again with the normals constant, as without it
                self.slopes_skip = True
                self.max_outer += 1
                rec["retry"] = "constant normals"
                log.info("refine pass %d: %s with the normals' slopes; again with constant normals",
                         self.outer - 1, rec["status"])
                continue
            if sol is None:
                if final:
                    break
                self.converged = True  # keep the last accepted point; the final pass runs from it
                continue
            xs = np.asarray(sol["x"]).reshape(-1)
            obj_prev = self.obj_val
            V_new, T_new, AB = nlp.unpack_x(xs)
            Cp = np.asarray(nlp.nodes_fn(xs, pv)).T
            Y_new = np.asarray(nlp.Y_fn(xs, pv))
            rec.update(objective=float(sol["f"]), dv=float(np.linalg.norm(V_new, axis=1).sum()))
            if final:
                if self._after_final(sol, ok, rec, V_new, T_new, Y_new, Cp):
                    continue
                break
            if not ok:
                self.converged = True
                log.info("refine pass %d: %s; final pass from the last accepted point", self.outer - 1,
                         rec["status"])
                continue
            self._after_chart(rec, obj_prev, V_new, T_new, Y_new, AB, Cp, charts)
        if self.bar is not None:
            self.bar.close()
        return self._result()

    def _after_final(self, sol, ok, rec, V_new, T_new, Y_new, Cp) -> bool:
        """Take a final pass's nodes; True when another final pass follows (fixed, rescue, retry)."""
        body, path, P, free, o = self.body, self.path, self.P, self.free, self.o
        self.V0, self.tau, self.Ys = V_new, T_new, Y_new
        self.final_ok = ok
        self.final_g = np.asarray(sol["g"]).reshape(-1)
        if len(free):
            q, d, f = body.surface.closest(Cp[free])
            rec["residual"] = float(d.max())
            rec["move"] = float(np.linalg.norm(Cp[free] - P[free], axis=1).max())
            P[free] = Cp[free]
            self.facet[free] = f
        if not ok and self.facet_state is not None and self._after_failed_repass(rec):
            return True
        if ok and not self.fixed_stage and len(free) and not path.user_normals:
            # the in-facet moves change the local normals of the cones: solve once more with the nodes
            # fixed and the normals of the returned nodes, so every constraint holds where it is checked.
            # A large turn (a node moved onto a boulder's flank) can leave that fixed pass infeasible: the facet
            # pass is repeated first with the new normals, the nodes still free in their (handed-over) facets
            # (and again when the fixed pass fails, _after_failed_repass)
            # an acceptable (not optimal) facet pass can leave a chord a fraction of a millimetre over its bound:
            # shorten it inside the facet, then the fixed pass re-solves the arrivals at the moved nodes
            n_short = 0
            if o.max_hop is not None and float(np.linalg.norm(np.diff(P, axis=0), axis=1).max()) > float(o.max_hop):
                n_short = _shorten_chords(body, P, self.facet, self.fixed, o.max_hop)
            if n_short:
                rec["shortened"] = n_short
            N_new = local_normals(body.surface, P[free], body.normal_radius)
            turn = float(np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", N_new, self.Nn[free]), -1, 1))).max())
            rec["normal_turn_deg"] = turn
            self.facet_state = tuple(a.copy() for a in (P, self.facet, self.V0, self.tau, self.Ys))
            self.state_fixed_failed = False
            if turn > NORMAL_REPASS_DEG and self.normal_repasses < NORMAL_REPASSES:
                self.Nn[free] = N_new
                self.planes = _interior_planes(body, self.Ys, self.nlp)
                self.normal_repasses += 1
                rec["repass"] = self.normal_repasses
                return True
            if turn > 1e-3 or n_short:
                self.Nn[free] = N_new
                self.planes = _interior_planes(body, self.Ys, self.nlp)
                self._fix_nodes()
                return True
        if not ok and o.rescue and not self.fixed_stage and len(free):
            # the facet pass stalled (iteration limit, infeasible): fix the nodes where it ended (on the mesh,
            # chords shortened in-facet to the bound) and re-solve the launches with a proximal term about the
            # last iterate (the Gauss-Newton Hessian has almost no curvature along the times of flight)
            Pr = P.copy()
            Pr[free] = q
            n_short = _shorten_chords(body, Pr, self.facet, self.fixed, o.max_hop)
            chords = np.linalg.norm(np.diff(Pr, axis=0), axis=1)[self.nlp.chord_hops]
            if o.max_hop is None or not len(chords) or float(chords.max()) <= float(o.max_hop) * (1 + 1e-9):
                P[free] = Pr[free]
                if not path.user_normals:
                    self.Nn[free] = local_normals(body.surface, P[free], body.normal_radius)
                self.planes = _interior_planes(body, self.Ys, self.nlp)
                self._fix_nodes(rescue=1)
                rec.update(rescue="fixed", shortened=n_short)
                return True
            rec["rescue"] = "skipped: a chord stays over max_hop with the nodes fixed"
        if not ok and o.rescue and self.fixed_stage and self.rescue_stage < 2 and len(free):
            # the fixed-node pass did not converge either: keep the times of flight of the last facet iterate and
            # solve the launches alone (a square arrival system with the cones, escape and clearance as bounds)
            if self.tau_fix is not None:
                self.tau, self.V0 = self.tau_fix, self.V_fix
            self.rescue_stage = 2
            rec["rescue"] = "fixed_tof"
            return True
        if not ok and self.retries < o.final_retries and o.max_hop is not None and not self.fixed_stage:
            # the projection lengthened a chord that sat on its bound: more margin, one more chart pass
            chords = np.linalg.norm(np.diff(P, axis=0), axis=1)
            self.margin = np.maximum(self.margin, chords - float(o.max_hop) + 2 * self.chart_tol)
            self.retries += 1
            self.converged = False
            self.max_outer = self.outer + 1
            rec["retry"] = True
            return True
        return False

    def _fix_nodes(self, rescue: int = 0):
        """The next final pass keeps every node where it is (rescue 1: with the proximal term); the launches and
        times of flight it starts from are kept for the fixed-tof rescue."""
        self.fixed_stage, self.rescue_stage = True, rescue
        self.tau_fix, self.V_fix = self.tau.copy(), self.V0.copy()

    def _restore_facet_state(self):
        """Back to the last converged facet pass: its nodes, launches and arcs, the normals at its nodes."""
        P, free = self.P, self.free
        P[:], self.facet[:], self.V0, self.tau, self.Ys = (a.copy() for a in self.facet_state)
        self.Nn[free] = local_normals(self.body.surface, P[free], self.body.normal_radius)
        self.planes = _interior_planes(self.body, self.Ys, self.nlp)

    def _after_failed_repass(self, rec) -> bool:
        """A pass after a converged facet pass failed; True when another pass follows from that facet pass.

        * its fixed pass (normals of its nodes) failed: a facet pass with those normals, the nodes free again;
        * a facet pass repeated with new normals failed: its fixed pass, unless that failed already.
        """
        if self.path.user_normals or self.rescue_stage:
            return False
        if self.fixed_stage:
            if self.normal_repasses >= NORMAL_REPASSES:
                return False
            self._restore_facet_state()
            self.state_fixed_failed = True
            self.fixed_stage = False
            self.normal_repasses += 1
            rec["repass"] = f"{self.normal_repasses} (the fixed pass failed)"
            return True
        if self.state_fixed_failed:
            return False
        self._restore_facet_state()
        rec["repass"] = "failed: fixed pass from the previous facet pass"
        self._fix_nodes()
        return True

    def _after_chart(self, rec, obj_prev, V_new, T_new, Y_new, AB, Cp, charts):
        """Project a chart pass's nodes onto the mesh (backtracking far ones), resize the trust boxes, stop test."""
        body, path, P, free, fixed, o = self.body, self.path, self.P, self.free, self.fixed, self.o
        H, steps, chart_tol = self.H, self.steps, self.chart_tol
        self.obj_val = obj_val = rec["objective"]
        self.V0, self.tau, self.Ys = V_new, T_new, Y_new
        move = np.abs(AB * steps[:, None]).max(axis=1)
        move[fixed] = 0.0
        res = np.zeros(H + 1)
        if len(free):
            q, d, f = body.surface.closest(Cp[free])
            res[free] = d
            n_back = self._backtrack(q, d, f, AB, charts) if o.backtrack else 0
            if o.backtrack:
                rec["backtracked"] = n_back
            if n_back:
                rec["residual_before_backtrack"] = float(res.max())
                res[free] = d
            P[free], self.facet[free] = q, f
            if not path.user_normals:
                self.Nn[free] = local_normals(body.surface, q, body.normal_radius)
        active = np.abs(AB).max(axis=1) > 0.98
        shrink = np.maximum(0.5 * move, 0.05 * self.step0)
        self.steps = steps = np.where(fixed, 1.0, np.where(res > chart_tol, np.minimum(steps, shrink),
                                                           np.where(active, np.minimum(2 * steps, self.max_step),
                                                                    steps)))
        self.planes = _interior_planes(body, self.Ys, self.nlp)
        rec.update(residual=float(res.max()), move=float(move.max()),
                   max_step=float(steps[~fixed].max()) if len(free) else 0.0)
        log.info("refine pass %d: %s, %d iterations, dv %.6g m/s, node move %.3g m, residual %.3g m",
                 self.outer - 1, rec["status"], rec["iterations"], rec["dv"], rec["move"], rec["residual"])
        if self.bar is not None:
            self.bar.set_postfix(dv=f"{rec['dv']:.5f}", it=rec["iterations"])
        if float(move.max()) < o.move_tol or (np.isfinite(obj_prev) and abs(obj_prev - obj_val)
                                              <= o.pass_rtol * abs(obj_val)):
            self.converged = True

    def _backtrack(self, q, d, f, AB, charts) -> int:
        """Move chart points far off the mesh back along their charts (q, d, f updated in place); the count."""
        body, P, free, fixed, facet, steps = self.body, self.P, self.free, self.fixed, self.facet, self.steps
        chart_tol, max_hop = self.chart_tol, self.o.max_hop
        # a node whose chart point is far off the mesh (the fit missed a boulder or a cliff) would jump onto
        # terrain the pass never saw: backtrack its move along the chart until the point is on the mesh
        far = np.nonzero(d > BACKTRACK_FACTOR * chart_tol)[0]
        n_back = 0
        for k in far:
            j = free[k]
            a, b = AB[j] * steps[j]
            qk, dk, fk = P[j], 0.0, facet[j]
            for s in BACKTRACK_STEPS:
                qs, ds, fs = body.surface.closest(chart_point(charts[j], s * a, s * b)[None])
                if float(ds[0]) <= chart_tol:
                    qk, dk, fk = qs[0], float(ds[0]), int(fs[0])
                    break
            q[k], d[k], f[k] = qk, dk, fk
            n_back += 1
        if n_back and max_hop is not None:
            # a backtracked node and a neighbour that moved fully can end farther apart than the chord bound:
            # those hops' free ends go back to where the pass started (which met the bound)
            Pn = P.copy()
            Pn[free] = q
            for _ in range(self.H):
                long_ = np.nonzero(np.linalg.norm(np.diff(Pn, axis=0), axis=1)
                                   > float(max_hop) * (1 - 2e-6) - chart_tol)[0]
                ends = [j for i in long_ for j in (i, i + 1) if not fixed[j] and not np.array_equal(Pn[j], P[j])]
                if not ends:
                    break
                for j in ends:
                    k = int(np.searchsorted(free, j))
                    Pn[j], q[k], d[k], f[k] = P[j], P[j], 0.0, facet[j]
                    n_back += 1
        return n_back

    def _result(self) -> dict:
        nlp, last = self.nlp, self.passes[-1]
        return {"nodes": self.P, "v0s": self.V0, "tofs": self.tau, "normals": self.Nn, "facets": self.facet,
                "passes": self.passes, "iterations": self.total_iter, "status": last["status"],
                "final_ok": bool(last["final"]) and self.final_ok, "converged": self.converged,
                "objective": self.obj_val, "build_time": self.build_time, "arc_time": nlp.arcs.time,
                "arc_evaluations": nlp.arcs.n_eval, "propagations": nlp.arcs.n_propagations,
                "gravity_evaluations": nlp.arcs.gravity_evaluations, "arcs": self.Ys, "nlp": nlp, "g": self.final_g}
