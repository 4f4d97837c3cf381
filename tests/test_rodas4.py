"""The integrator alone (model.rodas4), over a right-hand side that is not the servo valve's."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from model import rodas4 as R
from model._jit import NRT


@njit(_nrt=NRT)
def _linear(t, x, data, out):
    # a stiff linear system with a forcing: x0' = -lam (x0 - cos t), x1' = x0 - x1
    lam = data[0]
    out[0] = -lam * (x[0] - math.cos(t))
    out[1] = x[0] - x[1]


@njit(_nrt=NRT)
def _linear_jacobian(fun, data, t, x, f0, f1, atol, skip, jac):
    # the value and the analytic Jacobian of _linear, in the signature of R.jacobian
    fun(t, x, data, f0)
    jac[0, 0], jac[0, 1] = -data[0], 0.0
    jac[1, 0], jac[1, 1] = 1.0, -1.0
    return 1


@njit(_nrt=NRT)
def _solve(jac, x, t_end, data, S, J, atol, rtol, W, piv, skip):
    t = 0.0
    while t < t_end:
        h0 = min(S[R.S_H], t_end - t)
        outcome, h, _made = R.step(_linear, jac, data, S, J, t, x, h0, atol, rtol, skip, True, 10_000, W, piv)
        if outcome != R.STEP_OK:
            return -1.0
        t += h
        for i in range(x.shape[0]):
            x[i] = W[R.XN, i]
    return t


def _run(jac):
    lam = 1e4
    x = np.array([1.0, 0.0])
    S, J = np.zeros(R.N_S), np.zeros(R.N_J, dtype=np.int64)
    S[R.S_H] = 1e-6
    W, piv, skip = R.workspace(2)
    t = _solve(jac, x, 2.0, np.array([lam]), S, J, np.full(2, 1e-10), 1e-8, W, piv, skip)
    assert t == 2.0
    # x0 follows cos t after the fast transient; the exact particular solution
    x0 = lam * (lam * math.cos(2.0) + math.sin(2.0)) / (lam**2 + 1)
    assert abs(x[0] - x0) < 1e-7
    assert 0 < J[R.J_NREJ] < J[R.J_NSTEP] < 3000  # the stiff transient costs steps, not failures
    return x, J


def test_the_method_alone_meets_its_tolerance():
    _run(R.jacobian)  # the Jacobian by forward differences


def test_an_analytic_jacobian_takes_the_differences_place():
    x_fd, J_fd = _run(R.jacobian)
    x_an, J_an = _run(_linear_jacobian)
    assert np.allclose(x_an, x_fd, rtol=1e-9, atol=1e-12)
    # per step: the value, the time derivative, five stages per attempt; and the two columns of
    # the differences, which the analytic Jacobian saves
    for J, per_step in ((J_fd, 4), (J_an, 2)):
        assert J[R.J_NFEV] == per_step * J[R.J_NSTEP] + 5 * (J[R.J_NSTEP] + J[R.J_NREJ])
