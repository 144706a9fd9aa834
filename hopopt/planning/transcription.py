"""The multiple-shooting NLP of ``refine_ipopt(integrator="rk4" | "rk4_graph" | "cvodes")`` (CasADi Opti + Ipopt).

Per hop the launch velocity v0_i and tau_i are variables and the arc is cut into ``n_intervals`` shooting
intervals (interior states are variables, continuity constraints join them), integrated by one of
:mod:`hopopt.planning.intervals`; the free nodes move in the tangent plane of their facet and are handed over to
the mesh after each pass (:func:`_refine_intervals`, module docstring of :mod:`hopopt.planning.refine`).

Stages: :func:`_start` (checks, scales, the seed arcs as initial guess), then per pass :func:`_build_pass` (the
NLP), :func:`_solve_pass` (Ipopt, the iterate unpacked, named violations) and :func:`_hand_over` (free nodes
onto the mesh); :func:`~hopopt.planning._paths._finish` polishes and reports.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..dynamics import propagate
from ..geometry import local_normals
from ._paths import (
    RefineResult,
    Violation,
    _escape_criterion,
    _escape_limits,
    _finish,
    _fixed_chord_violations,
    _limit_violations,
    _plane_basis,
    _polish_body,
    _prepare,
    _tof_limits,
)
from .intervals import _interval_function

log = logging.getLogger("hopopt.planning.refine")


@dataclass
class _State:
    """The transcription's constants and its iterate between passes."""

    body: object
    path: object
    pbody: object
    o: object           # RefineOptions
    io: object          # IpoptOptions
    H: int
    M: int
    Ls: float
    Vs: float
    Ts: float
    eps: float
    cth2: float
    F: object
    keep: object
    tlo: np.ndarray
    thi: np.ndarray
    P: np.ndarray
    tau: np.ndarray
    V0: np.ndarray
    Xg: np.ndarray
    Nn: np.ndarray
    facet: np.ndarray
    free: np.ndarray
    step: float
    ipopt: dict
    max_outer: int


@dataclass
class _Pass:
    """One pass's NLP: the Opti problem and the expressions its solution is read from."""

    opti: object
    J: object
    Vh: object
    Th: object
    Xh: object
    ab: dict
    node_expr: list
    S: object
    E: object
    var: list
    pre: list
    clear_planes: tuple | None


def _start(body, nodes, tofs, v0, waypoint_mask, normals, max_hop, o, io) -> _State:
    """Checks, scales, the interval function and the seed arcs at the interval nodes (the initial guess)."""
    max_outer = 8 if io.max_outer is None else io.max_outer
    max_iter = 500 if o.max_iter is None else o.max_iter
    M = 12 if io.n_intervals is None else int(io.n_intervals)
    if M < 1:
        raise ValueError(f"n_intervals must be >= 1, got {io.n_intervals!r}")
    path = _prepare(body, nodes, tofs, v0, waypoint_mask, normals, o.surface_tol)
    pbody = _polish_body(body, o.polish)
    H = len(path.tofs)
    Ls = float(body.radius)
    Vs = float(np.sqrt(body.gm / body.radius))
    Ts = float(np.median(path.tofs))
    eps = (1e-4 * Vs) if io.speed_eps is None else float(io.speed_eps)
    cth2 = np.cos(np.deg2rad(o.max_cone_deg)) ** 2
    F, keep = _interval_function(body, io.integrator, H * M, int(io.n_substeps))
    tlo, thi = _tof_limits(path.tofs, o.tof_bounds)
    if not o.free_tof:
        tlo, thi = path.tofs.copy(), path.tofs.copy()

    # initial guess: the seed arcs at the interval nodes
    P = path.nodes.copy()
    tau = np.clip(path.tofs.copy(), tlo, thi)
    V0 = path.v0s.copy()
    Xg = np.empty((H, M + 1, 6))
    for i in range(H):
        tr = propagate(body, P[i], V0[i], tau[i], rtol=1e-9)
        Xg[i] = tr.state_at(np.linspace(0, tau[i], M + 1))
    if o.node_step is None:
        step = 0.25 * float(np.median(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    else:
        step = float(o.node_step)
    step = max(step, 1e-6 * Ls)
    opts = {"print_level": 0, "hessian_approximation": "limited-memory", "tol": 1e-9,
            "acceptable_tol": 1e-6, "max_iter": int(max_iter), "mu_strategy": "adaptive",
            "limited_memory_max_history": 20}
    if io.ipopt_options:
        opts.update(io.ipopt_options)
    return _State(body, path, pbody, o, io, H, M, Ls, Vs, Ts, eps, cth2, F, keep, tlo, thi, P, tau, V0, Xg,
                  path.normals.copy(), path.facets.copy(), np.nonzero(~path.fixed)[0], step, opts, int(max_outer))


def _build_pass(s: _State, max_hop) -> _Pass:
    """The NLP of one pass around the current iterate (nodes in their facets' tangent planes)."""
    import casadi as ca

    body, path, H, M, Ls, Vs, Ts, P = s.body, s.path, s.H, s.M, s.Ls, s.Vs, s.Ts, s.P
    opti = ca.Opti()
    # nodes: fixed, or in the tangent plane of their facet
    node_expr = []
    ab = {}
    for j in range(H + 1):
        if path.fixed[j]:
            node_expr.append(ca.DM(P[j]))
        else:
            ab[j] = opti.variable(2)
            opti.set_initial(ab[j], 0.0)
            opti.subject_to(opti.bounded(-s.step / Ls, ab[j], s.step / Ls))
            basis = _plane_basis(body.mesh.face_normals[s.facet[j]])
            node_expr.append(ca.DM(P[j]) + Ls * (ca.DM(basis.T) @ ab[j]))
    Vh = opti.variable(3, H)  # v0 / Vs
    Th = opti.variable(1, H)  # tau / Ts
    Xh = opti.variable(6, H * (M - 1)) if M > 1 else None  # interior states, scaled
    opti.set_initial(Vh, (s.V0 / Vs).T)
    opti.set_initial(Th, s.tau[None] / Ts)
    sc = ca.DM(np.r_[np.full(3, Ls), np.full(3, Vs)])
    starts, dts = [], []
    for i in range(H):
        starts.append(ca.vertcat(node_expr[i], Vs * Vh[:, i]))
        for k in range(1, M):
            col = Xh[:, i * (M - 1) + k - 1]
            starts.append(col * sc)
        dts += [Ts * Th[0, i] / M] * M
    if Xh is not None:
        xs = np.r_[np.full(3, Ls), np.full(3, Vs)]
        opti.set_initial(Xh, np.concatenate([s.Xg[i, 1:M] / xs for i in range(H)]).T)
    S = ca.horzcat(*starts)
    E = s.F(S, ca.horzcat(*dts))
    defect_cols, arrive = [], []
    for i in range(H):
        for k in range(M - 1):
            defect_cols.append((E[:, i * M + k] - starts[i * M + k + 1]) / sc)
        arrive.append((E[:3, i * M + M - 1] - node_expr[i + 1]) / Ls)
    if defect_cols:
        dc = ca.horzcat(*defect_cols)
        opti.subject_to(ca.vec(dc) == 0)
    ar = ca.horzcat(*arrive)
    opti.subject_to(ca.vec(ar) == 0)
    # cones (scaled speeds)
    lc, lp, dcn, dp = [], [], [], []
    for i in range(H):
        v = Vh[:, i]
        n0 = ca.DM(s.Nn[i])
        vn = ca.dot(v, n0)
        lc.append(vn * vn - s.cth2 * ca.dot(v, v))
        lp.append(vn)
        vf = -E[3:, i * M + M - 1] / Vs
        nf = ca.DM(s.Nn[i + 1])
        vfn = ca.dot(vf, nf)
        dcn.append(vfn * vfn - s.cth2 * ca.dot(vf, vf))
        dp.append(vfn)
    for c, p in ((lc, lp), (dcn, dp)):
        opti.subject_to(ca.vertcat(*c) >= 0)
        opti.subject_to(ca.vertcat(*p) >= 0)
    if s.o.escape:
        grav = body.gravity_function("callback")
        if _escape_criterion(s.o.escape) == "rotating":  # inertial launch velocity v0 + omega x r0 (scaled)
            w = ca.DM(np.asarray(body.omega, float))
            vin = [Vh[:, i] + ca.cross(w, node_expr[i]) / Vs for i in range(H)]
        else:
            vin = [Vh[:, i] for i in range(H)]
        ec = ca.vertcat(*[2 * grav(node_expr[i])[0] / Vs**2 - ca.dot(vin[i], vin[i]) for i in range(H)])
        opti.subject_to(ec >= 0)
    pre, var = [], []
    if max_hop is not None:
        var = [i for i in range(H) if not (path.fixed[i] and path.fixed[i + 1])]
        pre = _fixed_chord_violations(path, max_hop)
        if var:
            mh = ca.vertcat(*[(max_hop**2 - ca.sumsqr(node_expr[i + 1] - node_expr[i])) / Ls**2 for i in var])
            opti.subject_to(mh >= 0)
    clear_planes = None
    if M > 1:
        # clearance planes of the interior nodes' closest facets (from the current guess)
        pts = s.Xg[:, 1:M, :3].reshape(-1, 3)
        q_cl, _, fq = body.surface.closest(pts)
        n_cl = body.mesh.face_normals[fq]
        hc = ca.vertcat(*[(ca.dot(Xh[:3, c] * Ls - ca.DM(q_cl[c]), ca.DM(n_cl[c])) - s.o.clearance_min) / Ls
                          for c in range(len(pts))])
        opti.subject_to(hc >= 0)
        clear_planes = (q_cl, n_cl)
    opti.subject_to(opti.bounded(ca.DM(s.tlo[None] / Ts), Th, ca.DM(s.thi[None] / Ts)))
    sp2 = ca.sum1(Vh * Vh)
    if s.o.objective == "sum_speed":
        J = ca.sum2(ca.sqrt(sp2 + (s.eps / Vs) ** 2))
    else:
        J = ca.sum2(sp2)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False, "ipopt.sb": "yes"}, s.ipopt)
    return _Pass(opti, J, Vh, Th, Xh, ab, node_expr, S, E, var, pre, clear_planes)


def _solve_pass(s: _State, nlp: _Pass, max_hop) -> tuple:
    """Solve one pass; its iterate unpacked into ``s`` (V0, tau, interior states); (status, ok, record, newP,
    violations, value function)."""
    H, M, Ls, Vs = s.H, s.M, s.Ls, s.Vs
    ts = time.perf_counter()
    try:
        sol = nlp.opti.solve()
        val = sol.value
        solver_ok = True
    except RuntimeError:
        val = nlp.opti.debug.value
        solver_ok = False
    st = nlp.opti.stats()
    status = str(st.get("return_status", "unknown"))
    if status == "Solve_Succeeded" or status == "Solved_To_Acceptable_Level":
        solver_ok = True
    it = int(st.get("iter_count", 0))
    solver_time = time.perf_counter() - ts
    nlp_time = sum(float(v) for k, v in st.items() if k.startswith("t_wall_nlp"))
    obj_val = float(val(nlp.J))
    # unpack
    s.V0 = np.asarray(val(nlp.Vh)).reshape(3, H).T * Vs
    s.tau = np.asarray(val(nlp.Th)).reshape(H) * s.Ts
    newP = s.P.copy()
    for j in s.free:
        newP[j] = np.asarray(val(nlp.node_expr[j])).reshape(3)
    s.Xg[:, 0, :3] = newP[:-1]
    s.Xg[:, 0, 3:] = s.V0
    if M > 1:
        Xs = np.asarray(val(nlp.Xh)).reshape(6, H * (M - 1)).T * np.r_[np.full(3, Ls), np.full(3, Vs)]
        s.Xg[:, 1:M] = Xs.reshape(H, M - 1, 6)
    Svals = np.asarray(val(nlp.S)).reshape(6, H * M)
    Evals = np.asarray(val(nlp.E)).reshape(6, H * M)
    viol = nlp.pre + _nlp_violations(s.body, newP, s.V0, Svals, Evals, s.Nn, M, s.o.max_cone_deg, s.o.escape, max_hop,
                                     set(nlp.var) if max_hop is not None else set(), nlp.clear_planes,
                                     s.o.clearance_min, 1e-6 * Ls, 1e-6 * Vs)
    record = {"iterations": it, "status": status, "objective": obj_val, "function_time": nlp_time,
              "n_jac_g": int(st.get("n_call_nlp_jac_g", 0)), "n_g": int(st.get("n_call_nlp_g", 0)),
              "solver_time": solver_time}
    return status, solver_ok, record, newP, viol, val


def _hand_over(s: _State, nlp: _Pass, newP, val) -> tuple[float, float]:
    """Project the free nodes onto the mesh (new facets, local normals); (projection distance, largest move) [m]."""
    body, path = s.body, s.path
    proj, moved = 0.0, 0.0
    if len(s.free):
        moved = float(np.abs(np.stack([np.asarray(val(nlp.ab[j])).reshape(2) for j in s.free])).max() * s.Ls)
        q, d, f = body.surface.closest(newP[s.free])
        proj = float(d.max())
        newP[s.free] = q
        s.facet[s.free] = f
        if not path.user_normals:
            s.Nn[s.free] = local_normals(body.surface, q, body.normal_radius)
    s.P = newP
    s.Xg[:, 0, :3] = s.P[:-1]
    return proj, moved


def _refine_intervals(t0, body, nodes, tofs, *, v0, waypoint_mask, normals, max_hop, o, io) -> RefineResult:
    """refine_ipopt with ``integrator`` "rk4", "rk4_graph" or "cvodes": passes of the NLP until the free nodes
    lie on their facets (``o``: :class:`RefineOptions`, ``io``: :class:`IpoptOptions`)."""
    s = _start(body, nodes, tofs, v0, waypoint_mask, normals, max_hop, o, io)
    passes, total_iter, solver_time = [], 0, 0.0
    status, obj_val, solver_ok, viol = "not run", float("nan"), False, []
    for outer in range(max(1, s.max_outer)):
        nlp = _build_pass(s, max_hop)
        status, solver_ok, rec, newP, viol, val = _solve_pass(s, nlp, max_hop)
        total_iter += rec["iterations"]
        solver_time += rec.pop("solver_time")
        obj_val = rec["objective"]
        proj, moved = _hand_over(s, nlp, newP, val)
        passes.append({"iterations": rec["iterations"], "status": status, "objective": obj_val, "projection": proj,
                       "node_move": moved, "function_time": rec["function_time"],
                       "n_jac_g": rec["n_jac_g"], "n_g": rec["n_g"]})
        log.info("refine_ipopt pass %d: %s, %d iterations, objective %.6g, projection %.3g m",
                 outer, status, rec["iterations"], obj_val, proj)
        # done when the nodes are on their facets and (local normals) have stopped moving
        settled = moved < 0.99 * s.step and (s.path.user_normals or moved < 0.02 * body.normal_radius)
        # stalled: the objective repeats (facet / normal hand-over can settle into a 2-cycle)
        stalled = any(len(passes) > k and abs(passes[-1 - k]["objective"] - obj_val) <= io.pass_rtol * abs(obj_val)
                      for k in (1, 2))
        if not solver_ok or (proj <= o.surface_tol and settled) or stalled:
            break
    if len(s.free) and passes[-1]["projection"] > o.surface_tol:
        log.info("refine_ipopt: free nodes still %.3g m off their facet planes after %d passes; "
                 "the verified hops use the projected nodes", passes[-1]["projection"], len(passes))
    stats = {"status": status, "objective": obj_val, "solver_time": solver_time, "outer_iterations": len(passes),
             "passes": passes, "seed_dv": s.path.seed_dv, "n_intervals": s.M, "integrator": io.integrator,
             "nlp_dv": float(np.linalg.norm(s.V0, axis=1).sum()), "surface_residual": passes[-1]["projection"]}
    msg = f"Ipopt: {status} after {total_iter} iterations in {len(passes)} pass(es)"
    return _finish(t0, s.P, s.tau, s.V0, s.pbody, o.polish_tol, o.max_cone_deg, max_hop, o.clearance_min, o.escape,
                   solver_ok and not viol, msg, total_iter, stats, viol, o.angle_tol_deg)


def _nlp_violations(body, P, V0, Svals, Evals, Nn, M, max_cone_deg, escape, max_hop, var_hops, clear_planes,
                    clearance_min, tol_len, tol_speed, tol_deg=1e-3) -> list:
    """Named constraint violations (physical units) at the NLP's last (possibly failed) iterate.

    ``Svals``, ``Evals`` : (6, H*M) start and end states of every interval.
    """
    out = []
    H = len(V0)
    ves = _escape_limits(body, P, V0, escape)

    def add(name, i, amt, unit, text):
        out.append(Violation(name, int(i), float(amt), unit, f"hop {i}: {text}"))

    for i in range(H):
        cols = slice(i * M, (i + 1) * M)
        Ei, Si = Evals[:, cols], Svals[:, cols]
        if M > 1:
            dpos = np.linalg.norm(Ei[:3, :-1] - Si[:3, 1:], axis=0).max()
            if dpos > tol_len:
                add("continuity", i, dpos, "m", f"shooting defect {dpos:.3g} m")
        miss = float(np.linalg.norm(Ei[:3, -1] - P[i + 1]))
        if miss > tol_len:
            add("arrival", i, miss, "m", f"arrival misses node {i + 1} by {miss:.3g} m")
        _limit_violations(add, i, V0[i], -Ei[3:, -1], Nn[i], Nn[i + 1], None if ves is None else ves[i],
                          P[i + 1] - P[i] if max_hop is not None and i in var_hops else None,
                          max_cone_deg=max_cone_deg, angle_tol_deg=tol_deg, speed_tol=tol_speed, max_hop=max_hop,
                          chord_tol=tol_len)
        if clear_planes is not None and M > 1:
            q, nq = clear_planes
            h = np.einsum("ij,ij->i", Si[:3, 1:].T - q[i * (M - 1):(i + 1) * (M - 1)],
                          nq[i * (M - 1):(i + 1) * (M - 1)])
            short = clearance_min - float(h.min())
            if short > tol_len:
                add("clearance", i, short, "m", f"interval node {short:.3g} m below the clearance plane")
    return out

