"""Interval integrators of the multiple-shooting transcription (``refine_ipopt(integrator="rk4" | "rk4_graph"
| "cvodes")``): CasADi functions ``(X (6, n), dt (1, n)) -> X(dt)`` that carry n shooting intervals at once.

* ``"rk4"``: :func:`_rk4_callback_function`, fixed-step RK4 in NumPy (:func:`_rk4_numeric`) with the exact
  derivative of the discrete map as its sparse Jacobian; one batched gravity (tensor) call per stage;
* ``"rk4_graph"``: :func:`_rk4_function`, the same RK4 as a CasADi graph around
  :class:`~hopopt.planning._callbacks._BatchGravity` (CasADi AD);
* ``"cvodes"``: :func:`_cvodes_function`, CVODES per interval with ``body.gravity_function()``.

Every right-hand side is :func:`hopopt.dynamics.eom.state_derivative` and every variational block
:func:`hopopt.dynamics.eom.jacobian_blocks` (the one statement of the equations of motion).
"""

from __future__ import annotations

import numpy as np

from ..dynamics import eom
from ._callbacks import _BatchGravity, _callback_classes


def _rk4_function(body, n: int, n_sub: int):
    """CasADi Function (X (6, n), dt (1, n)) -> X(dt): n shooting intervals at once, RK4."""
    import casadi as ca

    bg = _BatchGravity(body.gravity, n)
    w = float(body.spin_rate)
    X = ca.MX.sym("X", 6, n)
    dt = ca.MX.sym("dt", 1, n)

    def f(Y):
        r, v = Y[:3, :], Y[3:, :]
        return eom.state_derivative(r, v, bg.fn(r), w)

    h = ca.repmat(dt / n_sub, 6, 1)
    Y = X
    for _ in range(n_sub):
        k1 = f(Y)
        k2 = f(Y + 0.5 * h * k1)
        k3 = f(Y + 0.5 * h * k2)
        k4 = f(Y + h * k3)
        Y = Y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    fn = ca.Function("hop_intervals_rk4", [X, dt], [Y], ["x", "dt"], ["xf"])
    return fn, bg


def _rk4_numeric(model, w: float, n_sub: int, X: np.ndarray, dt: np.ndarray, sens: bool):
    """Fixed-step RK4 of n intervals at once (NumPy); with ``sens`` also the exact derivative
    of the discrete map, (n, 6, 7) = d x_f / d (x0, dt).

    X : (n, 6) [m, m/s]; dt : (n,) [s]. Rotating frame, spin w about +z.
    """
    n = len(X)
    h = dt / n_sub

    def f(Y):  # (n, 6) states -> (n, 6) derivatives (eom is component-first: pass views transposed)
        ev = model.evaluate(Y[:, :3], sens)
        return eom.state_derivative(Y[:, :3].T, Y[:, 3:].T, ev.acceleration.T, w).T, ev.gradient

    def df(T, dY):  # A(y) dY with A = [[0, I], [A_r, A_v]] = [[0, I], [T + W, C]] (eom.jacobian_blocks)
        Ar, Av = eom.jacobian_blocks(T, w)
        out = np.empty_like(dY)
        out[:, :3] = dY[:, 3:]
        out[:, 3:] = np.einsum("nij,njk->nik", Ar, dY[:, :3]) + np.einsum("ij,njk->nik", Av, dY[:, 3:])
        return out

    Y = X.copy()
    S = None
    if sens:
        S = np.zeros((n, 6, 7))
        S[:, :, :6] = np.eye(6)
        dh = np.zeros((n, 1, 7))
        dh[:, 0, 6] = 1.0 / n_sub
    hc = h[:, None]
    for _ in range(n_sub):
        k1, T1 = f(Y)
        k2, T2 = f(Y + 0.5 * hc * k1)
        k3, T3 = f(Y + 0.5 * hc * k2)
        k4, T4 = f(Y + hc * k3)
        if sens:
            hh = h[:, None, None]
            d1 = df(T1, S)
            d2 = df(T2, S + 0.5 * hh * d1 + 0.5 * k1[:, :, None] * dh)
            d3 = df(T3, S + 0.5 * hh * d2 + 0.5 * k2[:, :, None] * dh)
            d4 = df(T4, S + hh * d3 + k3[:, :, None] * dh)
            ksum = (k1 + 2 * k2 + 2 * k3 + k4) / 6
            S = S + hh / 6 * (d1 + 2 * d2 + 2 * d3 + d4) + ksum[:, :, None] * dh
        Y = Y + hc / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return Y, S


def _rk4_callback_function(body, n: int, n_sub: int):
    """CasADi callback (X (6, n), dt (1, n)) -> X(dt): RK4 in NumPy, exact discrete sensitivities
    as its sparse (block-diagonal) Jacobian; one batched gravity (tensor) call per RK4 stage."""
    import casadi as ca

    model, w = body.gravity, float(body.spin_rate)
    keep: list = []
    rows = np.repeat(np.arange(6 * n).reshape(n, 6), 6, axis=0).reshape(-1)  # per column block: 6 rows
    cols = np.repeat(np.arange(6 * n), 6)
    sp_x = ca.Sparsity.triplet(6 * n, 6 * n, rows.tolist(), cols.tolist())
    sp_t = ca.Sparsity.triplet(6 * n, n, np.arange(6 * n).tolist(), np.repeat(np.arange(n), 6).tolist())

    def unpack(arg):
        X = np.asarray(arg[0]).reshape(6, n, order="F").T.copy()
        dt = np.asarray(arg[1]).reshape(n).copy()
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(dt))):
            raise ValueError("non-finite state or interval length in the RK4 callback")
        return X, dt

    _, Named = _callback_classes()
    sp_in = [ca.Sparsity.dense(6, n), ca.Sparsity.dense(1, n)]

    class Jac(Named):
        def eval(self, arg):
            X, dt = unpack(arg)
            _, S = _rk4_numeric(model, w, n_sub, X, dt, True)
            return [ca.DM(sp_x, S[:, :, :6].transpose(0, 2, 1).reshape(-1)), ca.DM(sp_t, S[:, :, 6].reshape(-1))]

    class Step(Named):
        def eval(self, arg):
            X, dt = unpack(arg)
            Y, _ = _rk4_numeric(model, w, n_sub, X, dt, False)
            return [ca.DM(Y.T)]

    def jacobian(name, inames, onames, opts):
        return Jac(name, opts, keep, sp_in + [ca.Sparsity(6, n)], [sp_x, sp_t], inames, onames)

    cb = Step("hop_intervals_rk4cb", {}, keep, sp_in, [ca.Sparsity.dense(6, n)], ["x", "dt"], ["xf"], jacobian)
    return cb, keep


def _cvodes_function(body, n: int):
    """Same signature with CVODES per interval (gravity via body.gravity_function())."""
    import casadi as ca

    grav = body.gravity_function("callback")
    w = float(body.spin_rate)
    s = ca.MX.sym("s", 6)
    p = ca.MX.sym("p")
    r, v = s[:3], s[3:]
    ode = p * eom.state_derivative(r, v, grav(r)[1], w)
    integ = ca.integrator("hop_cvodes", "cvodes", {"x": s, "p": p, "ode": ode}, 0.0, 1.0,
                          {"reltol": 1e-10, "abstol": 1e-10 * float(body.radius)})
    x = ca.MX.sym("x", 6)
    dt = ca.MX.sym("dt")
    one = ca.Function("hop_interval_cvodes", [x, dt], [integ(x0=x, p=dt)["xf"]], ["x", "dt"], ["xf"])
    return one.map(n), integ


def _interval_function(body, integrator: str, n: int, n_sub: int):
    if integrator == "rk4":
        return _rk4_callback_function(body, n, n_sub)
    if integrator == "rk4_graph":
        return _rk4_function(body, n, n_sub)
    return _cvodes_function(body, n)
