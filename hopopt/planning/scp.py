"""Refinement of a seed multi-hop path by successive convexification (cvxpy + Clarabel).

Each iteration propagates every hop from its current (node, v0, tau) with the
state transition matrix (:func:`hopopt.dynamics.propagate` with ``stm=True``)
and linearises the arrival

    r_f(r0 + dr0, v0 + dv, tau + dtau) ~ r_f + Phi_rr dr0 + Phi_rv dv + v_f dtau,
    v_f(...)                            ~ v_f + Phi_vr dr0 + Phi_vv dv + a_f dtau,

with the free nodes moving in the tangent plane of their facet (dr = B^T dab).
The convex subproblem (second-order cone programme)

    min  sum_i |v0_i + dv_i| + lambda sum_i |s_i|_1
    s.t. linearised arrival = next node + s_i          (virtual buffer s_i)
         |v - (v.n) n| <= tan(theta) (v.n)             (launch cone, exact)
         same for -v_f (linearised)                    (landing cone)
         |v0_i + dv_i| <= v_e(r0) + grad v_e . dr0     (escape, linearised; with RefineOptions
                                                        escape="rotating" the left side is the inertial
                                                        |v0_i + dv_i + w x (r0 + dr0)|, w the spin)
         |r_{i+1} - r_i| <= max_hop                    (chord, exact in the planes)
         |dv|_inf, |dtau|, |dab|_inf <= trust region

is solved by Clarabel (cone, escape and chord constraints are elastic, with
penalties, so a subproblem from an infeasible seed stays feasible). The trial
point is then made (nearly) feasible by up to ``restore_steps`` Newton
corrections of v0 with the STM (tof and nodes fixed, as in solve_hop): the
linear model lacks the tof curvature 1/2 a_f dtau^2, and without this
restoration the buffer penalty, not the cost, decided every step (40+ slow
iterations instead of ~10). The step is accepted when the exact merit
sum |v0| + lambda sum |miss|_1 + penalties falls by at least 10 % of the
predicted decrease; the trust region grows or shrinks with that ratio, a tof
(or node) step that reverses the previous one halves that variable's own
interval, and lambda is raised 4x when the arrival multipliers reach it (exact
penalty). Free nodes are projected back onto the mesh after every step. The
loop ends when the convex model predicts no further decrease at a feasible
point (misses below ``miss_tol``); the hops are then polished with
:func:`hopopt.hop.solve_hop` like :func:`refine_ipopt`.
Clearance is not a constraint here (checked on the polished hops).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from .. import _validate as V
from .._validate import options_object
from ..dynamics import eom, propagate
from ..geometry import local_normals
from ._paths import (
    RefineOptions,
    RefineResult,
    Violation,
    _check_common,
    _check_fields,
    _escape_criterion,
    _finish,
    _fixed_chord_violations,
    _fold_options,
    _opt,
    _plane_basis,
    _polish_body,
    _prepare,
    _signature_with_deprecated,
    _tof_limits,
    _with,
)

__all__ = ["SCPOptions", "refine_scp"]

log = logging.getLogger(__name__)


def _linearise(body, P, V0, tau, rtol):
    """Per hop: arrival state (6,), STM (6, 6), arrival acceleration (3,)."""
    w = body.spin_rate
    out = []
    for i in range(len(tau)):
        tr = propagate(body, P[i], V0[i], tau[i], stm=True, rtol=rtol, dense=False)
        if not tr.success:
            raise RuntimeError(f"hop {i}: propagation failed: {tr.message}")
        xf = tr.final_state
        a = eom.acceleration(xf[:3], xf[3:], body.acceleration(xf[:3]), w)
        out.append((xf, tr.stm, a))
    return out


def _cross_mat(w):
    """(3, 3) matrix of ``x -> w x x``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _misses(lin, P):
    return np.stack([lin[i][0][:3] - P[i + 1] for i in range(len(lin))])


@dataclass(frozen=True)
class SCPOptions:
    """:func:`refine_scp`'s own settings (the shared ones are :class:`~hopopt.planning.refine.RefineOptions`).

    Attributes
    ----------
    miss_tol : float [m]
        Largest arrival miss at convergence.
    cost_rtol : float
        Relative change of sum |v0| below which the cost has stalled.
    trust0 : float
        Initial trust-region factor: |dv|_inf <= trust |v0_seed|, |dtau| <= trust tau, node moves
        <= trust * node_step / 0.3 (default node_step: a quarter of the median chord).
    penalty : float [(m/s)/m], optional
        Initial weight lambda of the arrival buffers; default 10 v_c / R. Raised 4x (up to 1e4x) whenever the
        subproblem's arrival multipliers reach it.
    solver : str
        cvxpy conic solver.
    restore_steps : int
        Newton corrections of v0 (STM, tof and nodes fixed) after each step, so the trial point is (nearly)
        feasible before the merit is compared.
    """

    miss_tol: float = 1e-4
    cost_rtol: float = 1e-8
    trust0: float = 0.3
    penalty: float | None = None
    solver: str = "CLARABEL"
    restore_steps: int = 2

    def __post_init__(self):
        _check_fields(self, {"miss_tol": _with(V.positive, "m"), "cost_rtol": V.nonnegative, "trust0": V.positive,
                             "penalty": _opt(V.positive), "restore_steps": V.nonnegative_int})
        if not isinstance(self.solver, str):
            raise ValueError(f"SCPOptions.solver must be the name of a cvxpy conic solver (e.g. 'CLARABEL'), "
                             f"got {type(self.solver).__name__}")

    @classmethod
    def coerce(cls, value, name: str = "scp"):
        return options_object(value, cls, name)


class _SCP:
    """The state of one SCP run: the iterate, the trust region, the penalties; one method per stage."""

    def __init__(self, body, path, max_hop, o: RefineOptions, so: SCPOptions):
        self.body, self.path, self.max_hop, self.o, self.so = body, path, max_hop, o, so
        self.rtol = 1e-10 if o.rtol is None else o.rtol
        self.H = H = len(path.tofs)
        self.Ls = Ls = float(body.radius)
        self.Vs = Vs = float(np.sqrt(body.gm / body.radius))
        self.lam = (10.0 * Vs / Ls) if so.penalty is None else float(so.penalty)
        self.lam_v = 10.0  # per m/s of cone or escape excess (the cost is O(1) per m/s)
        self.rotating = _escape_criterion(o.escape) == "rotating"
        self.omega = np.asarray(body.omega, float)
        self.lam_max = 1e4 * self.lam
        self.n_penalty = 0
        self.tan_c = np.tan(np.deg2rad(o.max_cone_deg))
        self.tlo, self.thi = _tof_limits(path.tofs, o.tof_bounds)
        self.P, self.V0 = path.nodes.copy(), path.v0s.copy()
        self.tau = np.clip(path.tofs.copy(), self.tlo, self.thi)
        self.Nn, self.facet = path.normals.copy(), path.facets.copy()
        self.free = free = np.nonzero(~path.fixed)[0]
        self.fidx = {int(j): k for k, j in enumerate(free)}
        self.step = (0.25 * float(np.median(np.linalg.norm(np.diff(self.P, axis=0), axis=1)))) \
            if o.node_step is None else float(o.node_step)
        self.v_scale = np.maximum(np.linalg.norm(self.V0, axis=1), 1e-3 * Vs)
        self.pre = _fixed_chord_violations(path, max_hop)
        self.lin = _linearise(body, self.P, self.V0, self.tau, self.rtol)
        self.phi = self.merit(self.V0, self.lin, self.P, self.Nn)
        self.trust = float(so.trust0)
        # per-variable factors (Rprop-like): a step that reverses the previous one halves that
        # hop's tof (or that node's) trust interval; the linear model in tof has no curvature
        self.f_tau, self.f_node = np.ones(H), np.ones(max(len(free), 1))
        self.prev_dt, self.prev_dab = np.zeros(H), np.zeros((max(len(free), 1), 2))
        self.accepted = self.rejected = 0
        self.history = [self.phi]
        self.status, self.solver_time = "max_iter", 0.0

    def cost_of(self, V):
        sp = np.linalg.norm(V, axis=1)
        return float(sp.sum() if self.o.objective == "sum_speed" else (sp**2).sum())

    def excess(self, V, lin, Pn, Nv):
        """Cone and escape excess [m/s] and chord excess [m] (what the elastic variables measure)."""
        path, max_hop = self.path, self.max_hop
        e_v, e_l = 0.0, 0.0
        for i in range(self.H):
            vf = lin[i][0][3:]
            for vec, n in ((V[i], Nv[i]), (-vf, Nv[i + 1])):
                vn = vec @ n
                e_v += max(0.0, float(np.linalg.norm(vec - vn * n) - self.tan_c * vn))
            if self.o.escape:
                # the speed the escape constraint limits: |v0| (paper), |v0 + omega x r0| (rotating)
                vin = V[i] + np.cross(self.omega, Pn[i]) if self.rotating else V[i]
                e_v += max(0.0, float(np.linalg.norm(vin) - self.body.escape_speed(Pn[i])))
            if max_hop is not None and not (path.fixed[i] and path.fixed[i + 1]):
                e_l += max(0.0, float(np.linalg.norm(Pn[i + 1] - Pn[i]) - max_hop))
        return e_v, e_l

    def merit(self, V, lin, Pn, Nv):
        e_v, e_l = self.excess(V, lin, Pn, Nv)
        return self.cost_of(V) + self.lam * float(np.abs(_misses(lin, Pn)).sum()) + self.lam_v * e_v + self.lam * e_l

    def subproblem(self):
        """The convex subproblem at the current iterate: (problem, its variables, the arrival constraints, bases)."""
        import cvxpy as cp

        H, free, fidx, body, path, o, max_hop = self.H, self.free, self.fidx, self.body, self.path, self.o, self.max_hop
        P, V0, tau, Nn, trust = self.P, self.V0, self.tau, self.Nn, self.trust
        dv = cp.Variable((H, 3))
        dt = cp.Variable(H)
        s = cp.Variable((H, 3))
        dab = cp.Variable((max(len(free), 1), 2))
        el = cp.Variable((H, 3), nonneg=True)  # elastic cone / escape excess [m/s]
        el_len = cp.Variable(H, nonneg=True)  # elastic chord excess [m]
        B = {int(j): _plane_basis(body.mesh.face_normals[self.facet[j]]) for j in free}

        def dr(j, dab=dab, B=B):
            return dab[fidx[j]] @ B[j] if j in fidx else np.zeros(3)

        cons, cost_terms, arr_cons = [], [], []
        for i in range(H):
            xf, Phi, af = self.lin[i]
            v = V0[i] + dv[i]
            dr0, dr1 = dr(i), dr(i + 1)
            rf = xf[:3] + Phi[:3, :3] @ dr0 + Phi[:3, 3:] @ dv[i] + xf[3:] * dt[i]
            vf = xf[3:] + Phi[3:, :3] @ dr0 + Phi[3:, 3:] @ dv[i] + af * dt[i]
            arr_cons.append(rf - (P[i + 1] + dr1) == s[i])
            for k, (vec, n) in enumerate(((v, Nn[i]), (-vf, Nn[i + 1]))):
                vn = vec @ n
                cons.append(cp.norm(vec - vn * n) <= self.tan_c * vn + el[i, k])
            if o.escape:
                U = float(body.potential(P[i]))
                ve = np.sqrt(2 * U)
                gv = body.acceleration(P[i]) / ve
                # rotating: the inertial launch velocity v0 + omega x r0, exact in (dv, dr0) like |v0|
                vin = v + np.cross(self.omega, P[i]) + _cross_mat(self.omega) @ dr0 if self.rotating else v
                cons.append(cp.norm(vin) <= ve + gv @ dr0 + el[i, 2])
            if max_hop is not None and not (path.fixed[i] and path.fixed[i + 1]):
                cons.append(cp.norm(P[i + 1] + dr1 - P[i] - dr0) <= max_hop + el_len[i])
            cons.append(cp.norm(dv[i], "inf") <= trust * self.v_scale[i])
            if o.free_tof:
                cons += [cp.abs(dt[i]) <= trust * self.f_tau[i] * tau[i], tau[i] + dt[i] >= self.tlo[i],
                         tau[i] + dt[i] <= self.thi[i]]
            else:
                cons.append(dt[i] == 0)
            cost_terms.append(cp.norm(v) if o.objective == "sum_speed" else cp.sum_squares(v))
        if len(free):
            cons.append(cp.abs(dab) <= np.repeat(trust * self.f_node[:, None] * self.step / 0.3, 2, axis=1))
        else:
            cons.append(dab == 0)
        prob = cp.Problem(cp.Minimize(cp.sum(cp.hstack(cost_terms)) + self.lam * cp.sum(cp.abs(s))
                                      + self.lam_v * cp.sum(el) + self.lam * cp.sum(el_len)), cons + arr_cons)
        return prob, dv, dt, s, dab, arr_cons, B

    def trial(self, dv, dt, dab, B):
        """The trial point of a step: nodes projected, v0 restored by Newton; (its state, its merit)."""
        body, path, free, so = self.body, self.path, self.free, self.so
        V_new = self.V0 + dv.value
        tau_new = self.tau + dt.value
        P_new = self.P.copy()
        for j in free:
            P_new[j] = self.P[j] + dab.value[self.fidx[j]] @ B[int(j)]
        fac_new, N_new = self.facet.copy(), self.Nn.copy()
        if len(free):
            q, _, f = body.surface.closest(P_new[free])
            P_new[free], fac_new[free] = q, f
            if not path.user_normals:
                N_new[free] = local_normals(body.surface, q, body.normal_radius)
        lin_new = None
        try:
            lin_new = _linearise(body, P_new, V_new, tau_new, self.rtol)
            # restoration: Newton on v0 (tof and nodes fixed) to hit the nodes, as solve_hop does;
            # the linear model has no tof curvature (1/2 a_f dtau^2), so the raw step misses
            for _ in range(so.restore_steps):
                miss = _misses(lin_new, P_new)
                if np.abs(miss).max() < 0.1 * so.miss_tol:
                    break
                V_try = V_new - np.stack([np.linalg.solve(lin_new[i][1][:3, 3:], miss[i]) for i in range(self.H)])
                lin_try = _linearise(body, P_new, V_try, tau_new, self.rtol)
                if np.abs(_misses(lin_try, P_new)).sum() >= np.abs(miss).sum():
                    break
                V_new, lin_new = V_try, lin_try
            phi_new = self.merit(V_new, lin_new, P_new, N_new)
        except (RuntimeError, np.linalg.LinAlgError):
            phi_new = np.inf
        return (P_new, V_new, tau_new, fac_new, N_new, lin_new), phi_new

    def iterate(self, it: int) -> bool:
        """One SCP iteration (a subproblem, and a step accepted or rejected); True when the loop ends."""
        import cvxpy as cp

        so = self.so
        prob, dv, dt, s, dab, arr_cons, B = self.subproblem()
        ts = time.perf_counter()
        try:
            prob.solve(solver=so.solver)
        except cp.error.SolverError as exc:
            self.status = f"convex solver failed: {exc}"
            return True
        self.solver_time += time.perf_counter() - ts
        if prob.status not in ("optimal", "optimal_inaccurate"):
            self.status = f"subproblem {prob.status}"
            return True
        predicted = float(prob.value)
        # exact-penalty check: arrival multipliers at the bound lambda mean the buffers are cheaper than
        # feasibility; raise lambda (and re-evaluate the merit of the current point) and solve again
        ymax = max(float(np.abs(c.dual_value).max()) for c in arr_cons)
        if ymax > 0.98 * self.lam and self.lam < self.lam_max and float(np.abs(s.value).max()) > 0.1 * so.miss_tol:
            self.lam *= 4.0
            self.phi = self.merit(self.V0, self.lin, self.P, self.Nn)
            self.n_penalty += 1
            return False
        new, phi_new = self.trial(dv, dt, dab, B)
        phi = self.phi
        dec_pred = phi - predicted
        feasible = float(np.linalg.norm(_misses(self.lin, self.P), axis=1).max()) < so.miss_tol
        if dec_pred <= so.cost_rtol * phi and feasible:
            self.status = "converged"  # the convex model sees no further decrease at a feasible point
            return True
        rho = (phi - phi_new) / dec_pred if dec_pred > 0 else (1.0 if phi_new <= phi else -1.0)
        if rho > 0.1 or (dec_pred <= 1e-14 * max(phi, 1e-300) and phi_new <= phi * (1 + 1e-12)):
            return self.accept(it, new, phi_new, rho, dt, dab)
        self.rejected += 1
        self.trust *= 0.4
        if self.trust < 1e-9:
            self.status = "trust region collapsed"
            return True
        return False

    def accept(self, it, new, phi_new, rho, dt, dab) -> bool:
        """Take the trial point; adapt the trust region; True when converged."""
        self.accepted += 1
        miss_old = float(np.abs(_misses(self.lin, self.P)).max())
        self.P, self.V0, self.tau, self.facet, self.Nn, self.lin = new
        flip = dt.value * self.prev_dt < 0
        self.f_tau = np.where(flip, 0.5 * self.f_tau, np.minimum(1.2 * self.f_tau, 1.0))
        flip_n = np.einsum("ij,ij->i", dab.value, self.prev_dab) < 0
        self.f_node = np.where(flip_n, 0.5 * self.f_node, np.minimum(1.2 * self.f_node, 1.0))
        self.prev_dt, self.prev_dab = dt.value.copy(), dab.value.copy()
        change = abs(self.phi - phi_new) / max(self.phi, 1e-300)
        self.phi = phi_new
        self.history.append(self.phi)
        max_miss = float(np.linalg.norm(_misses(self.lin, self.P), axis=1).max())
        log.debug("scp %d: merit %.8g, max miss %.3g m, trust %.3g, rho %.3g, dt %s, lam %.3g", it, self.phi,
                  max_miss, self.trust, rho, np.round(dt.value, 3), self.lam)
        if rho > 0.5:
            self.trust = min(2.0 * self.trust, 1.0)
        elif rho < 0.25:
            self.trust *= 0.5
        if max_miss < self.so.miss_tol and change < self.so.cost_rtol and miss_old < 10 * self.so.miss_tol:
            self.status = "converged"
            return True
        return False

    def report(self) -> tuple[bool, list, dict, str]:
        """(converged or feasible, violations at the last iterate, stats, message)."""
        H, Ls, Vs, P, lin, path, max_hop, so = self.H, self.Ls, self.Vs, self.P, self.lin, self.path, self.max_hop, \
            self.so
        max_miss = float(np.linalg.norm(_misses(lin, P), axis=1).max())
        e_v, e_l = self.excess(self.V0, lin, P, self.Nn)
        status = self.status
        if status in ("max_iter", "trust region collapsed") and max_miss < so.miss_tol:
            status += " (feasible)"
        ok = status.startswith("converged") or status.endswith("(feasible)")
        viol = list(self.pre)
        if e_v > 1e-6 * Vs:
            viol.append(Violation("cone_or_escape", None, e_v, "m/s",
                                  f"cone / escape constraints exceeded by {e_v:.3g} m/s in total at the last iterate"))
        for i in range(H):
            m = float(np.linalg.norm(lin[i][0][:3] - P[i + 1]))
            if m > max(so.miss_tol, 1e-6 * Ls):
                viol.append(Violation("arrival", i, m, "m", f"hop {i}: arrival misses node {i + 1} by {m:.3g} m"))
            if max_hop is not None and not (path.fixed[i] and path.fixed[i + 1]):
                c = float(np.linalg.norm(P[i + 1] - P[i]))
                if c - max_hop > 1e-6 * Ls:
                    viol.append(Violation("max_hop", i, c - max_hop, "m",
                                          f"hop {i}: chord {c:.4g} m > max_hop {max_hop:g} m"))
        stats = {"status": status, "objective": self.cost_of(self.V0), "accepted": self.accepted,
                 "rejected": self.rejected, "trust": self.trust, "max_miss": max_miss, "history": self.history,
                 "penalty": self.lam, "penalty_increases": self.n_penalty, "solver_time": self.solver_time,
                 "seed_dv": path.seed_dv, "nlp_dv": float(np.linalg.norm(self.V0, axis=1).sum())}
        msg = f"SCP: {status} after {self.accepted + self.rejected} iterations ({self.accepted} accepted)"
        return ok, viol, stats, msg


def refine_scp(body, nodes, tofs, *, v0=None, waypoint_mask=None, normals=None, max_hop: float | None = None,
               options: RefineOptions | dict | None = None, scp: SCPOptions | dict | None = None,
               **deprecated) -> RefineResult:
    """Optimise a seed multi-hop path by successive convexification.

    Parameters
    ----------
    body, nodes, tofs, v0, waypoint_mask, normals, max_hop
        As in :func:`hopopt.planning.refine.refine_ipopt`.
    options : RefineOptions or dict, optional
        The settings shared with ``refine_ipopt``. ``objective="sum_speed_squared"`` uses sum |v0|^2 in the
        subproblem; ``clearance_min`` is only checked on the polished hops (no clearance constraint in the
        SOCP); ``max_iter``: SCP iterations, accepted and rejected (default 60); ``rtol``: propagation
        tolerance (default 1e-10).
    scp : SCPOptions or dict, optional
        Convergence, trust region, penalty, conic solver, restoration steps.
    **deprecated
        The fields of :class:`RefineOptions` and :class:`SCPOptions` as keywords still work for one release,
        with a ``DeprecationWarning`` naming the new spelling.

    Returns
    -------
    RefineResult
        ``stats``: ``status``, ``objective`` (sum |v0| before polish), ``accepted``,
        ``rejected``, ``trust`` (final factor), ``max_miss`` [m], ``history``
        (merit per accepted step), ``solver_time`` [s], ``seed_dv``.
    """
    import cvxpy  # noqa: F401 - fail here, before any work, when cvxpy is absent

    t0 = time.perf_counter()
    g = _fold_options("refine_scp", {"options": (RefineOptions, options), "scp": (SCPOptions, scp)}, deprecated)
    o, so = g["options"], g["scp"]
    _check_common(o.max_cone_deg, o.objective, max_hop, o.clearance_min)
    path = _prepare(body, nodes, tofs, v0, waypoint_mask, normals, o.surface_tol)
    pbody = _polish_body(body, o.polish)
    run = _SCP(body, path, max_hop, o, so)
    for it in range(int(60 if o.max_iter is None else o.max_iter)):
        if run.iterate(it):
            break
    ok, viol, stats, msg = run.report()
    return _finish(t0, run.P, run.tau, run.V0, pbody, o.polish_tol, o.max_cone_deg, max_hop, o.clearance_min,
                   o.escape, ok and not viol, msg, run.accepted + run.rejected, stats, viol, o.angle_tol_deg)


refine_scp.__signature__ = _signature_with_deprecated(refine_scp, (RefineOptions, SCPOptions))
