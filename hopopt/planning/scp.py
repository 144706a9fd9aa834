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
         |v0_i + dv_i| <= v_e(r0) + grad v_e . dr0     (escape, linearised)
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

import numpy as np

from ..dynamics import propagate
from ..geometry import local_normals
from .refine import RefineResult, Violation, _check_common, _finish, _plane_basis, _polish_body, _prepare, _tof_limits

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
        g = body.acceleration(xf[:3])
        a = np.array([g[0] + 2 * w * xf[4] + w * w * xf[0], g[1] - 2 * w * xf[3] + w * w * xf[1], g[2]])
        out.append((xf, tr.stm, a))
    return out


def _misses(lin, P):
    return np.stack([lin[i][0][:3] - P[i + 1] for i in range(len(lin))])


def refine_scp(body, nodes, tofs, *, v0=None, waypoint_mask=None, max_hop: float | None = None,
               max_cone_deg: float = 45.0, escape: bool = True, clearance_min: float = 0.0,
               objective: str = "sum_speed", polish=True, free_tof: bool = True, tof_bounds=None,
               normals=None, surface_tol: float = 1e-3, max_iter: int = 60, miss_tol: float = 1e-4,
               cost_rtol: float = 1e-8, trust0: float = 0.3, penalty: float | None = None,
               node_step: float | None = None, polish_tol: float = 1e-3, rtol: float = 1e-10,
               solver: str = "CLARABEL", angle_tol_deg: float = 0.1, restore_steps: int = 2) -> RefineResult:
    """Optimise a seed multi-hop path by successive convexification.

    Parameters
    ----------
    body, nodes, tofs, v0, waypoint_mask, max_hop, max_cone_deg, escape, objective, polish,
    free_tof, tof_bounds, normals, surface_tol, polish_tol, angle_tol_deg
        As in :func:`hopopt.planning.refine.refine_ipopt`. ``objective="sum_speed_squared"``
        uses sum |v0|^2 in the subproblem.
    clearance_min : float [m]
        Only checked on the polished hops (no clearance constraint in the SOCP).
    max_iter : int
        SCP iterations (accepted and rejected steps).
    miss_tol : float [m]
        Largest arrival miss at convergence.
    cost_rtol : float
        Relative change of sum |v0| below which the cost has stalled.
    trust0 : float
        Initial trust-region factor: |dv|_inf <= trust |v0_seed|, |dtau| <= trust tau,
        node moves <= trust * node_step / 0.3 (default node_step: a quarter of the
        median chord).
    penalty : float [(m/s)/m], optional
        Initial weight lambda of the arrival buffers; default 10 v_c / R. Raised
        4x (up to 1e4x) whenever the subproblem's arrival multipliers reach it.
    rtol : float
        Propagation tolerance.
    solver : str
        cvxpy conic solver.
    restore_steps : int
        Newton corrections of v0 (STM, tof and nodes fixed) after each step, so
        the trial point is (nearly) feasible before the merit is compared.

    Returns
    -------
    RefineResult
        ``stats``: ``status``, ``objective`` (sum |v0| before polish), ``accepted``,
        ``rejected``, ``trust`` (final factor), ``max_miss`` [m], ``history``
        (merit per accepted step), ``solver_time`` [s], ``seed_dv``.
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    _check_common(max_cone_deg, objective, max_hop, clearance_min)
    path = _prepare(body, nodes, tofs, v0, waypoint_mask, normals, surface_tol)
    pbody = _polish_body(body, polish)
    H = len(path.tofs)
    Ls = float(body.radius)
    Vs = float(np.sqrt(body.gm / body.radius))
    lam = (10.0 * Vs / Ls) if penalty is None else float(penalty)
    lam_v = 10.0  # per m/s of cone or escape excess (the cost is O(1) per m/s)
    lam_max = 1e4 * lam
    n_penalty = 0
    tan_c = np.tan(np.deg2rad(max_cone_deg))
    tlo, thi = _tof_limits(path.tofs, tof_bounds)
    P, V0 = path.nodes.copy(), path.v0s.copy()
    tau = np.clip(path.tofs.copy(), tlo, thi)
    Nn, facet = path.normals.copy(), path.facets.copy()
    free = np.nonzero(~path.fixed)[0]
    fidx = {int(j): k for k, j in enumerate(free)}
    step = (0.25 * float(np.median(np.linalg.norm(np.diff(P, axis=0), axis=1)))) if node_step is None \
        else float(node_step)
    v_scale = np.maximum(np.linalg.norm(V0, axis=1), 1e-3 * Vs)

    pre = []
    if max_hop is not None:
        for i in range(H):
            c = float(np.linalg.norm(P[i + 1] - P[i]))
            if path.fixed[i] and path.fixed[i + 1] and c > max_hop:
                pre.append(Violation("max_hop", i, c - max_hop, "m",
                                     f"hop {i}: fixed nodes {i} and {i + 1} are {c:.4g} m apart > max_hop "
                                     f"{max_hop:g} m", "input"))

    def cost_of(V):
        sp = np.linalg.norm(V, axis=1)
        return float(sp.sum() if objective == "sum_speed" else (sp**2).sum())

    def excess(V, lin, Pn, Nv):
        """Cone and escape excess [m/s] and chord excess [m] (what the elastic variables measure)."""
        e_v, e_l = 0.0, 0.0
        for i in range(H):
            vf = lin[i][0][3:]
            for vec, n in ((V[i], Nv[i]), (-vf, Nv[i + 1])):
                vn = vec @ n
                e_v += max(0.0, float(np.linalg.norm(vec - vn * n) - tan_c * vn))
            if escape:
                e_v += max(0.0, float(np.linalg.norm(V[i]) - body.escape_speed(Pn[i])))
            if max_hop is not None and not (path.fixed[i] and path.fixed[i + 1]):
                e_l += max(0.0, float(np.linalg.norm(Pn[i + 1] - Pn[i]) - max_hop))
        return e_v, e_l

    def merit(V, lin, Pn, Nv):
        e_v, e_l = excess(V, lin, Pn, Nv)
        return cost_of(V) + lam * float(np.abs(_misses(lin, Pn)).sum()) + lam_v * e_v + lam * e_l

    lin = _linearise(body, P, V0, tau, rtol)
    phi = merit(V0, lin, P, Nn)
    trust = float(trust0)
    # per-variable factors (Rprop-like): a step that reverses the previous one halves that
    # hop's tof (or that node's) trust interval; the linear model in tof has no curvature
    f_tau, f_node = np.ones(H), np.ones(max(len(free), 1))
    prev_dt, prev_dab = np.zeros(H), np.zeros((max(len(free), 1), 2))
    accepted = rejected = 0
    history = [phi]
    status, solver_time = "max_iter", 0.0
    for it in range(int(max_iter)):
        dv = cp.Variable((H, 3))
        dt = cp.Variable(H)
        s = cp.Variable((H, 3))
        dab = cp.Variable((max(len(free), 1), 2))
        el = cp.Variable((H, 3), nonneg=True)  # elastic cone / escape excess [m/s]
        el_len = cp.Variable(H, nonneg=True)  # elastic chord excess [m]
        B = {int(j): _plane_basis(body.mesh.face_normals[facet[j]]) for j in free}

        def dr(j, dab=dab, B=B):
            return dab[fidx[j]] @ B[j] if j in fidx else np.zeros(3)

        cons, cost_terms, arr_cons = [], [], []
        for i in range(H):
            xf, Phi, af = lin[i]
            v = V0[i] + dv[i]
            dr0, dr1 = dr(i), dr(i + 1)
            rf = xf[:3] + Phi[:3, :3] @ dr0 + Phi[:3, 3:] @ dv[i] + xf[3:] * dt[i]
            vf = xf[3:] + Phi[3:, :3] @ dr0 + Phi[3:, 3:] @ dv[i] + af * dt[i]
            arr_cons.append(rf - (P[i + 1] + dr1) == s[i])
            for k, (vec, n) in enumerate(((v, Nn[i]), (-vf, Nn[i + 1]))):
                vn = vec @ n
                cons.append(cp.norm(vec - vn * n) <= tan_c * vn + el[i, k])
            if escape:
                U = float(body.potential(P[i]))
                ve = np.sqrt(2 * U)
                gv = body.acceleration(P[i]) / ve
                cons.append(cp.norm(v) <= ve + gv @ dr0 + el[i, 2])
            if max_hop is not None and not (path.fixed[i] and path.fixed[i + 1]):
                cons.append(cp.norm(P[i + 1] + dr1 - P[i] - dr0) <= max_hop + el_len[i])
            cons.append(cp.norm(dv[i], "inf") <= trust * v_scale[i])
            if free_tof:
                cons += [cp.abs(dt[i]) <= trust * f_tau[i] * tau[i], tau[i] + dt[i] >= tlo[i],
                         tau[i] + dt[i] <= thi[i]]
            else:
                cons.append(dt[i] == 0)
            cost_terms.append(cp.norm(v) if objective == "sum_speed" else cp.sum_squares(v))
        if len(free):
            cons.append(cp.abs(dab) <= np.repeat(trust * f_node[:, None] * step / 0.3, 2, axis=1))
        else:
            cons.append(dab == 0)
        prob = cp.Problem(cp.Minimize(cp.sum(cp.hstack(cost_terms)) + lam * cp.sum(cp.abs(s))
                                      + lam_v * cp.sum(el) + lam * cp.sum(el_len)), cons + arr_cons)
        ts = time.perf_counter()
        try:
            prob.solve(solver=solver)
        except cp.error.SolverError as exc:
            status = f"convex solver failed: {exc}"
            break
        solver_time += time.perf_counter() - ts
        if prob.status not in ("optimal", "optimal_inaccurate"):
            status = f"subproblem {prob.status}"
            break
        predicted = float(prob.value)
        # exact-penalty check: arrival multipliers at the bound lambda mean the buffers are cheaper than
        # feasibility; raise lambda (and re-evaluate the merit of the current point) and solve again
        ymax = max(float(np.abs(c.dual_value).max()) for c in arr_cons)
        if ymax > 0.98 * lam and lam < lam_max and float(np.abs(s.value).max()) > 0.1 * miss_tol:
            lam *= 4.0
            phi = merit(V0, lin, P, Nn)
            n_penalty += 1
            continue
        V_new = V0 + dv.value
        tau_new = tau + dt.value
        P_new = P.copy()
        for j in free:
            P_new[j] = P[j] + dab.value[fidx[j]] @ B[int(j)]
        fac_new, N_new = facet.copy(), Nn.copy()
        if len(free):
            q, _, f = body.surface.closest(P_new[free])
            P_new[free], fac_new[free] = q, f
            if not path.user_normals:
                N_new[free] = local_normals(body.surface, q, body.normal_radius)
        try:
            lin_new = _linearise(body, P_new, V_new, tau_new, rtol)
            # restoration: Newton on v0 (tof and nodes fixed) to hit the nodes, as solve_hop does;
            # the linear model has no tof curvature (1/2 a_f dtau^2), so the raw step misses
            for _ in range(restore_steps):
                miss = _misses(lin_new, P_new)
                if np.abs(miss).max() < 0.1 * miss_tol:
                    break
                V_try = V_new - np.stack([np.linalg.solve(lin_new[i][1][:3, 3:], miss[i]) for i in range(H)])
                lin_try = _linearise(body, P_new, V_try, tau_new, rtol)
                if np.abs(_misses(lin_try, P_new)).sum() >= np.abs(miss).sum():
                    break
                V_new, lin_new = V_try, lin_try
            phi_new = merit(V_new, lin_new, P_new, N_new)
        except (RuntimeError, np.linalg.LinAlgError):
            phi_new = np.inf
        dec_pred = phi - predicted
        if dec_pred <= cost_rtol * phi and float(np.linalg.norm(_misses(lin, P), axis=1).max()) < miss_tol:
            status = "converged"  # the convex model sees no further decrease at a feasible point
            break
        rho = (phi - phi_new) / dec_pred if dec_pred > 0 else (1.0 if phi_new <= phi else -1.0)
        if rho > 0.1 or (dec_pred <= 1e-14 * max(phi, 1e-300) and phi_new <= phi * (1 + 1e-12)):
            accepted += 1
            miss_old = float(np.abs(_misses(lin, P)).max())
            P, V0, tau, facet, Nn, lin = P_new, V_new, tau_new, fac_new, N_new, lin_new
            flip = dt.value * prev_dt < 0
            f_tau = np.where(flip, 0.5 * f_tau, np.minimum(1.2 * f_tau, 1.0))
            flip_n = np.einsum("ij,ij->i", dab.value, prev_dab) < 0
            f_node = np.where(flip_n, 0.5 * f_node, np.minimum(1.2 * f_node, 1.0))
            prev_dt, prev_dab = dt.value.copy(), dab.value.copy()
            change = abs(phi - phi_new) / max(phi, 1e-300)
            phi = phi_new
            history.append(phi)
            max_miss = float(np.linalg.norm(_misses(lin, P), axis=1).max())
            log.debug("scp %d: merit %.8g, max miss %.3g m, trust %.3g, rho %.3g, dt %s, lam %.3g", it, phi, max_miss,
                      trust, rho, np.round(dt.value, 3), lam)
            if rho > 0.5:
                trust = min(2.0 * trust, 1.0)
            elif rho < 0.25:
                trust *= 0.5
            if max_miss < miss_tol and change < cost_rtol and miss_old < 10 * miss_tol:
                status = "converged"
                break
        else:
            rejected += 1
            trust *= 0.4
            if trust < 1e-9:
                status = "trust region collapsed"
                break
    max_miss = float(np.linalg.norm(_misses(lin, P), axis=1).max())
    e_v, e_l = excess(V0, lin, P, Nn)
    if status in ("max_iter", "trust region collapsed") and max_miss < miss_tol:
        status += " (feasible)"
    ok = status.startswith("converged") or status.endswith("(feasible)")
    viol = list(pre)
    if e_v > 1e-6 * Vs:
        viol.append(Violation("cone_or_escape", None, e_v, "m/s",
                              f"cone / escape constraints exceeded by {e_v:.3g} m/s in total at the last iterate"))
    for i in range(H):
        m = float(np.linalg.norm(lin[i][0][:3] - P[i + 1]))
        if m > max(miss_tol, 1e-6 * Ls):
            viol.append(Violation("arrival", i, m, "m", f"hop {i}: arrival misses node {i + 1} by {m:.3g} m"))
        if max_hop is not None and not (path.fixed[i] and path.fixed[i + 1]):
            c = float(np.linalg.norm(P[i + 1] - P[i]))
            if c - max_hop > 1e-6 * Ls:
                viol.append(Violation("max_hop", i, c - max_hop, "m",
                                      f"hop {i}: chord {c:.4g} m > max_hop {max_hop:g} m"))
    stats = {"status": status, "objective": cost_of(V0), "accepted": accepted, "rejected": rejected, "trust": trust,
             "max_miss": max_miss, "history": history,
             "penalty": lam, "penalty_increases": n_penalty, "solver_time": solver_time, "seed_dv": path.seed_dv,
             "nlp_dv": float(np.linalg.norm(V0, axis=1).sum())}
    msg = f"SCP: {status} after {accepted + rejected} iterations ({accepted} accepted)"
    return _finish(t0, P, tau, V0, pbody, polish_tol, max_cone_deg, max_hop, clearance_min, escape,
                   ok and not viol, msg, accepted + rejected, stats, viol, angle_tol_deg)
