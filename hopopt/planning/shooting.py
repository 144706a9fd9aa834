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
  the projection);
* constraints: arrival r_i(tau_i) = r_{i+1}; launch cone v.n_i >= cos(theta) sqrt(|v|^2 + eps^2),
  same for -v_f at n_{i+1} (smooth second-order-cone form, normals fixed per pass); escape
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

import numpy as np
from scipy.spatial import cKDTree

from ..dynamics import Integrator, propagate
from ..geometry import local_normals

log = logging.getLogger(__name__)

HESSIANS = ("limited-memory", "gauss-newton")
#: the facet and fixed passes may take this many times the chart passes' Ipopt iterations
FINAL_ITER_FACTOR = 3
#: chart points farther than this many chart_tol off the mesh are backtracked along the chart (halving the move)
BACKTRACK_FACTOR = 4.0
BACKTRACK_STEPS = (0.5, 0.25, 0.125, 0.0625)
#: largest scaled constraint violation of such a chart pass's last iterate (1e-3 ~ a few cm of arrival)
USABLE_VIOLATION = 1e-3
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
        w = self.w
        return np.array([g[0] + 2 * w * v[1] + w * w * r[0], g[1] - 2 * w * v[0] + w * w * r[1], g[2]])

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


# ---------------------------------------------------------------------------------------- the NLP
class ShootingNLP:
    """One CasADi/Ipopt NLP for a path; charts, normals, planes and bounds are parameters.

    Built once per refinement and solved once per pass (warm-started).
    """

    def __init__(self, body, H, m, fixed, *, max_cone_deg, escape, max_hop, clearance_min, objective, eps,
                 Vs, tof_scale, hessian, rtol, method, ipopt_options, max_iter, chord_margin):
        import casadi as ca

        self.ca = ca
        self.H, self.m, self.fixed = H, np.asarray(m, int), np.asarray(fixed, bool)
        self.arcs = HopArcs(body, m, rtol=rtol, method=method)
        self.F, self._keep = arcs_function(self.arcs, hessian)
        K = self.arcs.K
        self.K = K
        self.Vs, self.ts = float(Vs), np.asarray(tof_scale, float)
        nx = 3 * H + H + 2 * (H + 1)
        x = ca.MX.sym("x", nx)
        V = ca.reshape(x[:3 * H], 3, H) * Vs
        T = x[3 * H:4 * H].T * ca.DM(self.ts[None])
        AB = ca.reshape(x[4 * H:], 2, H + 1)
        # parameters: charts (17 per node), node step scales (1), cone normals (3 per node), 2U per hop,
        # clearance planes (6 per interior point), chord bound
        n_ch = 17 * (H + 1)
        n_p = n_ch + (H + 1) + 3 * (H + 1) + H + 6 * H * max(K, 1) + H + 9 * (H + 1)
        p = ca.MX.sym("p", n_p)
        o = 0
        CH = ca.reshape(p[o:o + n_ch], 17, H + 1)
        o += n_ch
        STEP = p[o:o + H + 1].T
        o += H + 1
        NN = ca.reshape(p[o:o + 3 * (H + 1)], 3, H + 1)
        o += 3 * (H + 1)
        U2 = p[o:o + H].T
        o += H
        PL = ca.reshape(p[o:o + 6 * H * max(K, 1)], 6, H * max(K, 1))
        o += 6 * H * max(K, 1)
        MH = p[o:o + H]  # chord bound per hop
        o += H
        TRI = ca.reshape(p[o:o + 9 * (H + 1)], 9, H + 1)
        nodes, tri = [], []
        for j in range(H + 1):
            ch = CH[:, j]
            a, b = STEP[j] * AB[0, j], STEP[j] * AB[1, j]
            nodes.append(chart_point(ch, a, b))
            if not self.fixed[j]:
                for k in range(3):
                    tri.append(TRI[3 * k, j] * a + TRI[3 * k + 1, j] * b - TRI[3 * k + 2, j])
        X = ca.vertcat(ca.horzcat(*nodes[:-1]), V, T)
        Y = self.F(X)
        cth = float(np.cos(np.deg2rad(max_cone_deg)))
        g, lbg, ubg, names = [], [], [], []

        g_hops: list = []

        def add(expr, lo, hi, name, hops):
            g.append(expr)
            k = expr.numel()
            lbg.extend([lo] * k)
            ubg.extend([hi] * k)
            names.extend([name] * k)
            g_hops.extend(hops)

        e2 = (eps / Vs) ** 2
        # arrival in units of Vs * tau_seed (its Jacobian in the scaled speeds is O(1)); 1e-6 ~ 0.1 mm here
        arr = ca.horzcat(*[(Y[:3, i] - nodes[i + 1]) / float(Vs * self.ts[i]) for i in range(H)])
        add(ca.vec(arr), 0.0, 0.0, "arrival", np.repeat(np.arange(H), 3).tolist())
        lc, dc = [], []
        for i in range(H):
            v = V[:, i] / Vs
            lc.append(ca.dot(v, NN[:, i]) - cth * ca.sqrt(ca.dot(v, v) + e2))
            vf = -Y[3:6, i] / Vs
            dc.append(ca.dot(vf, NN[:, i + 1]) - cth * ca.sqrt(ca.dot(vf, vf) + e2))
        add(ca.vertcat(*lc), 0.0, ca.inf, "launch_cone", list(range(H)))
        add(ca.vertcat(*dc), 0.0, ca.inf, "landing_cone", list(range(H)))
        if escape:
            # "rotating": the inertial launch velocity V_i + w x P_i (P_i the launch node, w the spin)
            Vi = [V[:, i] + ca.cross(ca.DM(np.asarray(body.omega, float)), nodes[i]) if escape == "rotating"
                  else V[:, i] for i in range(H)]
            add(ca.vertcat(*[(U2[i] - ca.dot(Vi[i], Vi[i])) / Vs**2 for i in range(H)]), 0.0, ca.inf, "escape",
                list(range(H)))
        self.chord_hops = []
        if max_hop is not None:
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
                    hc.append(ca.dot(rk - PL[:3, c], PL[3:, c]) - clearance_min)
                    self.clear_idx.append((i, k, c))
            if hc:
                add(ca.vertcat(*hc), 0.0, ca.inf, "clearance", [i for i, _, _ in self.clear_idx])
        if tri:  # final pass: each free node inside its facet (chart = the facet's plane), else inactive
            add(ca.vertcat(*tri), -ca.inf, 0.0, "facet",
                [j for j in range(H + 1) if not self.fixed[j] for _ in range(3)])
        sp2 = ca.sum1((V / Vs) ** 2)
        J = ca.sum2(ca.sqrt(sp2 + e2)) if objective == "sum_speed" else ca.sum2(sp2)
        self.g_names = np.array(names)
        self.g_hops = np.array(g_hops, dtype=int)
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        opts = {"print_level": 0, "tol": 1e-7, "constr_viol_tol": 1e-7, "acceptable_tol": 1e-2,
                "acceptable_constr_viol_tol": 1e-5, "acceptable_obj_change_tol": 1e-6, "acceptable_iter": 3,
                "max_iter": int(max_iter),
                "mu_strategy": "adaptive", "hessian_approximation": "limited-memory" if hessian == "limited-memory"
                else "exact", "nlp_scaling_method": "gradient-based", "sb": "yes"}
        if hessian == "limited-memory":
            opts["limited_memory_max_history"] = 25
        if ipopt_options:
            opts.update(ipopt_options)
        prob = {"x": x, "p": p, "f": J, "g": ca.vertcat(*g)}
        self.solver = ca.nlpsol("refine_shooting", "ipopt", prob,
                                {"ipopt": opts, "print_time": False, "error_on_fail": False})
        # the facet and fixed passes decide what is returned: FINAL_ITER_FACTOR times the iterations
        opts_final = dict(opts, max_iter=int(FINAL_ITER_FACTOR * opts["max_iter"]))
        self.solver_final = ca.nlpsol("refine_shooting_final", "ipopt", prob,
                                      {"ipopt": opts_final, "print_time": False, "error_on_fail": False})
        self.nodes_fn = ca.Function("nodes", [x, p], [ca.horzcat(*nodes)])
        self.Y_fn = ca.Function("arcs", [x, p], [Y])
        self.nx, self.np_ = nx, n_p
        self.chord_margin = float(chord_margin)

    def pack_p(self, charts, steps, normals, U2, planes, max_hop, tri=None):
        K = max(self.K, 1)
        if tri is None:
            tri = np.tile([0.0, 0.0, 1.0], (self.H + 1, 3))
        pl = np.zeros((6, self.H * K))
        pl[5] = 1.0
        if planes is not None:
            pl[:, :planes.shape[1]] = planes
        mh = np.ones(self.H) if max_hop is None else np.broadcast_to(np.asarray(max_hop, float), (self.H,))
        return np.concatenate([np.asarray(charts).reshape(-1), np.asarray(steps, float),
                               np.asarray(normals).reshape(-1), np.asarray(U2, float), pl.T.reshape(-1), mh,
                               np.asarray(tri, float).reshape(-1)])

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


def solve_passes(body, path, *, max_cone_deg, escape, max_hop, clearance_min, objective, eps, tlo, thi,
                 m, hessian, rtol, final_rtol, method, ipopt_options, max_iter, max_outer, surface_tol,
                 node_step, move_tol, pass_rtol, progress, chart_tol=None, final_retries=2, backtrack=False):
    """Chart passes, then the final pass with every free node inside its facet. Returns a dict.

    ``backtrack``: a node whose chart point lands more than ``BACKTRACK_FACTOR`` chart_tol off the mesh moves
    back along its chart instead of being projected (``refine_ipopt``'s second attempt).
    """
    H = len(path.tofs)
    Vs = float(np.sqrt(body.gm / body.radius))
    fixed = path.fixed
    free = np.nonzero(~fixed)[0]
    if chart_tol is None:
        chart_tol = max(surface_tol, 0.02 * body.normal_radius)
    t_build = time.perf_counter()
    nlp = ShootingNLP(body, H, m, fixed, max_cone_deg=max_cone_deg, escape=escape, max_hop=max_hop,
                      clearance_min=clearance_min, objective=objective, eps=eps, Vs=Vs, tof_scale=path.tofs.copy(),
                      hessian=hessian, rtol=rtol, method=method, ipopt_options=ipopt_options, max_iter=max_iter,
                      chord_margin=0.0)
    build_time = time.perf_counter() - t_build
    P = path.nodes.copy()
    facet = path.facets.copy()
    Nn = path.normals.copy()
    V0 = path.v0s.copy()
    tau = np.clip(path.tofs.copy(), tlo, thi)
    chord0 = np.linalg.norm(np.diff(P, axis=0), axis=1)
    step0 = 0.25 * float(np.median(chord0)) if node_step is None else float(node_step)
    step0 = max(step0, 1e-3)
    steps = np.where(fixed, 1.0, step0)
    max_step = 4 * step0
    mh_final = None if max_hop is None else float(max_hop) * (1 - 2e-6)
    margin = np.zeros(H)  # extra chord margin per hop after a failed final pass

    def chart_radius(s):
        return max(2.0 * s, 3.0 * body.normal_radius)

    def u2_at(P):
        return 2.0 * np.asarray(body.potential(P[:-1]), float).reshape(H) if escape else np.zeros(H)

    X0 = np.vstack([P[:-1].T, V0.T, tau[None]])
    Ys, _ = nlp.arcs.evaluate(X0)
    planes = _interior_planes(body, Ys, nlp)
    passes, total_iter = [], 0
    status, obj_val = "not run", float("nan")
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=max_outer + 1, desc="refine", unit="pass", leave=False)
    # speeds: components within twice the largest seed or escape speed; tof: a factor tof_box per pass
    vmax = 2.0 * max(float(np.linalg.norm(V0, axis=1).max()),
                     float(np.sqrt(np.max(2.0 * np.asarray(body.potential(P), float)))))
    vbox = np.full(3 * H, vmax / Vs)
    tof_box = 2.0
    converged, final_g, final_ok, retries = False, None, False, 0
    fixed_stage = False  # the last solve: every node fixed, normals of the returned nodes
    outer = 0
    while True:
        final = outer >= max_outer or converged
        if final:
            nlp.arcs.rtol = final_rtol
            nlp.arcs.clear()
            charts = np.zeros((H + 1, 17))
            tri = np.tile([0.0, 0.0, 1.0], (H + 1, 3))
            fsteps = np.ones(H + 1)
            for j in range(H + 1):
                if fixed[j]:
                    charts[j, :3] = P[j]
                    charts[j, 3:12] = np.eye(3).reshape(-1)
                else:
                    charts[j], tri[j], fsteps[j] = facet_chart(body, P[j], int(facet[j]))
            # chord: the nodes are on the mesh, only the integration round-off is left as margin
            mh = None if mh_final is None else mh_final
            if fixed_stage and mh is not None:
                mh = 1e3 * mh  # the chords are constants now (checked at the returned nodes); no bound to violate
            pv = nlp.pack_p(charts, fsteps, Nn, u2_at(P), planes, mh, tri)
            ab_b = np.where(fixed[:, None] | fixed_stage, 0.0, 1.0) * np.ones((H + 1, 2))
        else:
            charts = np.zeros((H + 1, 17))
            for j in range(H + 1):
                if fixed[j]:
                    charts[j, :3] = P[j]
                    charts[j, 3:12] = np.eye(3).reshape(-1)
                else:
                    charts[j] = chart(body, P[j], int(facet[j]), Nn[j], chart_radius(steps[j]))
            mh = None
            if max_hop is not None:
                # chart passes keep 2 chart_tol of margin for the projection, but never below a chord the path
                # already has (a seed on the bound would start infeasible)
                cur = np.linalg.norm(np.diff(P, axis=0), axis=1)
                mh = np.minimum(float(max_hop) * (1 - 2e-6),
                                np.maximum(float(max_hop) - 2.0 * chart_tol - margin, cur))
            pv = nlp.pack_p(charts, steps, Nn, u2_at(P), planes, mh)
            ab_b = np.where(fixed[:, None], 0.0, 1.0) * np.ones((H + 1, 2))
        lo_t = np.maximum(tlo, tau / tof_box) / nlp.ts
        hi_t = np.minimum(thi, tau * tof_box) / nlp.ts
        lbx = np.concatenate([-vbox, lo_t, -ab_b.reshape(-1)])
        ubx = np.concatenate([vbox, hi_t, ab_b.reshape(-1)])
        x0 = nlp.pack_x(V0, tau, np.zeros((H + 1, 2)))
        n_ev0, n_pr0, ge0, at0 = (nlp.arcs.n_eval, nlp.arcs.n_propagations, nlp.arcs.gravity_evaluations,
                                  nlp.arcs.time)
        ts = time.perf_counter()
        err = None
        try:
            solver = nlp.solver_final if final else nlp.solver
            sol = solver(x0=x0, p=pv, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        except (RuntimeError, ValueError) as exc:  # a propagation failed inside the callback
            sol, err = None, str(exc)
        st = (nlp.solver_final if final else nlp.solver).stats()
        wall = time.perf_counter() - ts
        status = str(st.get("return_status", "unknown")) if err is None else f"exception: {err}"
        it = int(st.get("iter_count", 0))
        total_iter += it
        rec = {"pass": outer, "final": final, "stage": ("fixed" if fixed_stage else "facet") if final else "chart",
               "status": status, "iterations": it, "wall_time": wall,
               "callback_time": nlp.arcs.time - at0, "arc_evaluations": nlp.arcs.n_eval - n_ev0,
               "propagations": nlp.arcs.n_propagations - n_pr0,
               "gravity_evaluations": nlp.arcs.gravity_evaluations - ge0,
               "n_f": int(st.get("n_call_nlp_f", 0)), "n_g": int(st.get("n_call_nlp_g", 0)),
               "n_jac_g": int(st.get("n_call_nlp_jac_g", 0)), "n_hess": int(st.get("n_call_nlp_hess_l", 0))}
        passes.append(rec)
        outer += 1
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
        if bar is not None:
            bar.update(1)
        if sol is None:
            if final:
                break
            converged = True  # keep the last accepted point; the final pass runs from it
            continue
        xs = np.asarray(sol["x"]).reshape(-1)
        obj_prev = obj_val
        V_new, T_new, AB = nlp.unpack_x(xs)
        Cp = np.asarray(nlp.nodes_fn(xs, pv)).T
        Y_new = np.asarray(nlp.Y_fn(xs, pv))
        rec.update(objective=float(sol["f"]), dv=float(np.linalg.norm(V_new, axis=1).sum()))
        if final:
            V0, tau, Ys = V_new, T_new, Y_new
            final_ok = ok
            final_g = np.asarray(sol["g"]).reshape(-1)
            if len(free):
                q, d, f = body.surface.closest(Cp[free])
                rec["residual"] = float(d.max())
                rec["move"] = float(np.linalg.norm(Cp[free] - P[free], axis=1).max())
                P[free] = Cp[free]
                facet[free] = f
            if ok and not fixed_stage and len(free) and not path.user_normals:
                # the in-facet moves change the local normals of the cones: solve once more with the nodes
                # fixed and the normals of the returned nodes, so every constraint holds where it is checked
                N_new = local_normals(body.surface, P[free], body.normal_radius)
                turn = float(np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", N_new, Nn[free]), -1, 1))).max())
                rec["normal_turn_deg"] = turn
                if turn > 1e-3:
                    Nn[free] = N_new
                    planes = _interior_planes(body, Ys, nlp)
                    fixed_stage = True
                    continue
            if not ok and retries < final_retries and max_hop is not None and not fixed_stage:
                # the projection lengthened a chord that sat on its bound: more margin, one more chart pass
                chords = np.linalg.norm(np.diff(P, axis=0), axis=1)
                margin = np.maximum(margin, chords - float(max_hop) + 2 * chart_tol)
                retries += 1
                converged = False
                max_outer = outer + 1
                rec["retry"] = True
                continue
            break
        if not ok:
            converged = True
            log.info("refine pass %d: %s; final pass from the last accepted point", outer - 1, status)
            continue
        obj_val = rec["objective"]
        V0, tau, Ys = V_new, T_new, Y_new
        move = np.abs(AB * steps[:, None]).max(axis=1)
        move[fixed] = 0.0
        res = np.zeros(H + 1)
        if len(free):
            q, d, f = body.surface.closest(Cp[free])
            res[free] = d
            # a node whose chart point is far off the mesh (the fit missed a boulder or a cliff) would jump onto
            # terrain the pass never saw: backtrack its move along the chart until the point is on the mesh
            far = np.nonzero(d > BACKTRACK_FACTOR * chart_tol)[0] if backtrack else np.zeros(0, int)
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
                for _ in range(H):
                    long_ = np.nonzero(np.linalg.norm(np.diff(Pn, axis=0), axis=1)
                                       > float(max_hop) * (1 - 2e-6) - chart_tol)[0]
                    ends = [j for i in long_ for j in (i, i + 1) if not fixed[j] and not np.array_equal(Pn[j], P[j])]
                    if not ends:
                        break
                    for j in ends:
                        k = int(np.searchsorted(free, j))
                        Pn[j], q[k], d[k], f[k] = P[j], P[j], 0.0, facet[j]
                        n_back += 1
            if backtrack:
                rec["backtracked"] = n_back
            if n_back:
                rec["residual_before_backtrack"] = float(res.max())
                res[free] = d
            P[free], facet[free] = q, f
            if not path.user_normals:
                Nn[free] = local_normals(body.surface, q, body.normal_radius)
        active = np.abs(AB).max(axis=1) > 0.98
        shrink = np.maximum(0.5 * move, 0.05 * step0)
        steps = np.where(fixed, 1.0, np.where(res > chart_tol, np.minimum(steps, shrink),
                                              np.where(active, np.minimum(2 * steps, max_step), steps)))
        planes = _interior_planes(body, Ys, nlp)
        rec.update(residual=float(res.max()), move=float(move.max()),
                   max_step=float(steps[~fixed].max()) if len(free) else 0.0)
        log.info("refine pass %d: %s, %d iterations, dv %.6g m/s, node move %.3g m, residual %.3g m",
                 outer - 1, status, it, rec["dv"], rec["move"], rec["residual"])
        if bar is not None:
            bar.set_postfix(dv=f"{rec['dv']:.5f}", it=it)
        if float(move.max()) < move_tol or (np.isfinite(obj_prev) and abs(obj_prev - obj_val)
                                            <= pass_rtol * abs(obj_val)):
            converged = True
    if bar is not None:
        bar.close()
    last = passes[-1]
    return {"nodes": P, "v0s": V0, "tofs": tau, "normals": Nn, "facets": facet, "passes": passes,
            "iterations": total_iter, "status": last["status"], "final_ok": bool(last["final"]) and final_ok,
            "converged": converged, "objective": obj_val, "build_time": build_time,
            "arc_time": nlp.arcs.time, "arc_evaluations": nlp.arcs.n_eval,
            "propagations": nlp.arcs.n_propagations, "gravity_evaluations": nlp.arcs.gravity_evaluations,
            "arcs": Ys, "nlp": nlp, "g": final_g}
