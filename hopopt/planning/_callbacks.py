"""CasADi callback bases shared by the refiners' transcriptions (:mod:`hopopt.planning.intervals`,
:mod:`hopopt.planning.shooting`): fixed-sparsity ``casadi.Callback`` classes and the batched gravity callback.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=1)
def _callback_classes():
    """(Fixed, Named): ``casadi.Callback`` bases with fixed input/output sparsities.

    ``Fixed(name, opts, keep, sp_in, sp_out, jacobian=None)`` appends itself to ``keep`` (CasADi
    holds no Python reference) and constructs; ``jacobian(name, inames, onames, opts)``, when given,
    builds its Jacobian callback (with ``enable_fd`` set, as CasADi's derivative checks need).
    ``Named`` adds input/output names. Subclasses implement ``eval``.
    """
    import casadi as ca

    class Fixed(ca.Callback):
        def __init__(self, name, opts, keep, sp_in, sp_out, jacobian=None):
            ca.Callback.__init__(self)
            self._sp_in, self._sp_out, self._jac = list(sp_in), list(sp_out), jacobian
            keep.append(self)
            self.construct(name, opts)

        def get_n_in(self):
            return len(self._sp_in)

        def get_n_out(self):
            return len(self._sp_out)

        def get_sparsity_in(self, i):
            return self._sp_in[i]

        def get_sparsity_out(self, i):
            return self._sp_out[i]

        def has_jacobian(self):
            return self._jac is not None

        def get_jacobian(self, name, inames, onames, opts):
            opts = dict(opts)
            opts["enable_fd"] = True
            return self._jac(name, inames, onames, opts)

    class Named(Fixed):
        def __init__(self, name, opts, keep, sp_in, sp_out, names_in, names_out, jacobian=None):
            self._names_in, self._names_out = list(names_in), list(names_out)
            Fixed.__init__(self, name, opts, keep, sp_in, sp_out, jacobian)

        def get_name_in(self, i):
            return self._names_in[i]

        def get_name_out(self, i):
            return self._names_out[i]

    return Fixed, Named


class _BatchGravity:
    """CasADi callback g(R) for many points at once: R (3, n) [m] -> g (3, n) [m/s^2].

    One numeric evaluation of ``model`` per call for all n points (the RK4
    stages of every shooting interval together), with the analytic tensors as
    its block-diagonal Jacobian. ``body.gravity_function()`` wraps one point
    per call; the ~200 us CasADi/Python glue per call made the per-point
    version 40x slower here (see benchmarks/refine.py).
    """

    def __init__(self, model, n: int):
        import casadi as ca

        keep: list = []
        self.keep = keep

        Fixed, _ = _callback_classes()
        rows = np.repeat(np.arange(3 * n).reshape(n, 3), 3, axis=0).reshape(-1)
        cols = np.repeat(np.arange(3 * n), 3)
        sp_t = ca.Sparsity.triplet(3 * n, 3 * n, rows.tolist(), cols.tolist())

        class Jac(Fixed):
            def eval(self, arg):
                r = np.asarray(arg[0]).T.copy()
                T = model.evaluate(r, True).gradient
                return [ca.DM(sp_t, T.reshape(-1))]

        class Field(Fixed):
            def eval(self, arg):
                r = np.asarray(arg[0]).T.copy()
                if not np.all(np.isfinite(r)):
                    raise ValueError("non-finite point in the gravity callback")
                return [ca.DM(model.evaluate(r, False).acceleration.T)]

        def jacobian(name, inames, onames, opts):
            return Jac(name, opts, keep, [ca.Sparsity.dense(3, n), ca.Sparsity(3, n)], [sp_t])

        self.fn = Field("batch_gravity", {}, keep, [ca.Sparsity.dense(3, n)], [ca.Sparsity.dense(3, n)], jacobian)
