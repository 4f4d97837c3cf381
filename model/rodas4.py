"""RODAS4, the compiled path's integrator: the method alone, for any right-hand side.

RODAS4 (Hairer & Wanner, *Solving ODEs II*, section IV.7) is a 6-stage, L-stable, stiffly accurate
Rosenbrock method of order 4 with an embedded order-3 solution for the error estimate and an
order-3 dense output. Each step takes one Jacobian and one LU of ``I / (h gamma) - J``, and no
Newton iteration, which suits a small stiff system.

As scipy keeps its methods (``integrate/_ivp/radau.py``, ...) apart from ``solve_ivp``'s events
and output, this module is the method only: the tableau, the LU, the dense output, the step-size
control (Gustafsson's predictive controller with the RODAS safety factors) and the Jacobian by
differences. It knows nothing of the servo valve: :func:`step` takes the right-hand side as
``fun(t, x, data, out)`` (a compiled function writing dx/dt into ``out``; ``data``, any value, a
tuple of arrays say, is passed through), the Jacobian as ``jac`` (see below), and a mask of the
Jacobian columns known to be zero. The hybrid driver (segments, events, output samples) is
:func:`model.compiled.integrate_chunk`; ``tests/test_rodas4.py`` drives the method alone over a
linear stiff system.

The Jacobian
------------
``jac`` is a compiled function with the signature of :func:`jacobian`,
``jac(fun, data, t, x, f0, f1, atol, skip, out) -> evaluations of the right-hand side made``: at
the step's start (t, x) it writes the value f(t, x) into ``f0`` and d f / dx into ``out`` (n, n),
zero in the columns with ``skip[j]`` (a step needs both, and an analytic Jacobian computes the
value on the way). :func:`jacobian` itself is one: ``fun``, then forward differences of it (one
evaluation more per column not skipped). Pass it where no analytic Jacobian is at hand
(``tests/test_rodas4.py``). An analytic one (the servo valve's,
:func:`model.compiled.jacobian_into`) need not call ``fun`` (it counts its value as one
evaluation), but its value must be ``fun``'s, to the bit, for the method to be the same. The time
derivative df/dt of a time-dependent right-hand side is always a forward difference
(:func:`time_derivative`).

Everything here is ``inline="always"`` (numba copies it into the driver, so the method costs no
calls) and allocates nothing: the caller passes the work arrays of :func:`workspace`.

State
-----
The step-size history lives in the first slots of the driver's float and integer state arrays:
``S[S_H]`` the next step to try, ``S[S_HACC]`` / ``S[S_ERRACC]`` the last accepted step and its
error (the predictive controller's memory); ``J[J_NACC]``, ``J[J_NREJ]``, ``J[J_NFEV]``,
``J[J_NSTEP]`` the counters. The driver numbers its own slots from ``N_S`` and ``N_J`` on.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit

S_H, S_HACC, S_ERRACC, N_S = range(4)
J_NACC, J_NREJ, J_NFEV, J_NSTEP, N_J = range(5)
# step outcomes
STEP_OK, STEP_TOO_SMALL, STEP_MAX_ATTEMPTS = range(3)
SQRT_EPS = 1.4901161193847656e-08  # the relative difference step of the Jacobian

# --- RODAS4 coefficients (Hairer & Wanner, Solving ODEs II, IV.7; "RODAS4" set) -------------------
GAMMA = 0.25
C2, C3, C4 = 0.386, 0.21, 0.63
D1, D2, D3, D4 = 0.25, -0.1043, 0.1035, -0.03620000000000023
A21 = 1.544
A31, A32 = 0.9466785280815826, 0.2557011698983284
A41, A42, A43 = 3.314825187068521, 2.896124015972201, 0.9986419139977817
A51, A52, A53, A54 = 1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950
C21 = -5.6688
C31, C32 = -2.430093356833875, -0.2063599157091915
C41, C42, C43 = -0.1073529058151375, -9.594562251023355, -20.47028614809616
C51, C52, C53, C54 = 7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160
C61, C62, C63, C64, C65 = (
    8.083246795921522,
    -7.981132988064893,
    -31.52159432874371,
    16.31930543123136,
    -6.058818238834054,
)
DD21, DD22, DD23, DD24, DD25 = (
    10.12623508344586,
    -7.487995877610167,
    -34.80091861555747,
    -7.992771707568823,
    1.025137723295662,
)
DD31, DD32, DD33, DD34, DD35 = (
    -0.6762803392801253,
    6.087714651680015,
    16.43084320892478,
    24.76722511418386,
    -6.594389125716872,
)
# the same coefficients as stage tables (row s: stage s + 1): the argument x + sum A[s, m] k_m,
# the increment terms sum G[s, m] k_m / h, the time t + C[s] h, the time-derivative term D[s] h
STAGE_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [A21, 0.0, 0.0, 0.0, 0.0],
        [A31, A32, 0.0, 0.0, 0.0],
        [A41, A42, A43, 0.0, 0.0],
        [A51, A52, A53, A54, 0.0],
        [A51, A52, A53, A54, 1.0],
    ]
)
STAGE_G = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [C21, 0.0, 0.0, 0.0, 0.0],
        [C31, C32, 0.0, 0.0, 0.0],
        [C41, C42, C43, 0.0, 0.0],
        [C51, C52, C53, C54, 0.0],
        [C61, C62, C63, C64, C65],
    ]
)
STAGE_C = np.array([0.0, C2, C3, C4, 1.0, 1.0])
STAGE_D = np.array([D1, D2, D3, D4, 0.0, 0.0])
SAFE, FAC_MIN, FAC_MAX = 0.9, 0.2, 6.0  # step-size factor bounds per step


@jit(inline="always")
def lu(a, piv):
    """In-place LU with partial pivoting of a small dense matrix; False if singular."""
    n = a.shape[0]
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for r in range(k + 1, n):
            if abs(a[r, k]) > big:
                big = abs(a[r, k])
                p = r
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for c in range(n):
                a[k, c], a[p, c] = a[p, c], a[k, c]
        inv = 1.0 / a[k, k]
        for r in range(k + 1, n):
            a[r, k] *= inv
            f = a[r, k]
            if f != 0.0:
                for c in range(k + 1, n):
                    a[r, c] -= f * a[k, c]
    return True


@jit(inline="always")
def lu_solve(a, piv, b):
    n = a.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for r in range(1, n):
        s = b[r]
        for c in range(r):
            s -= a[r, c] * b[c]
        b[r] = s
    for r in range(n - 1, -1, -1):
        s = b[r]
        for c in range(r + 1, n):
            s -= a[r, c] * b[c]
        b[r] = s / a[r, r]


@jit(inline="always")
def dense(s, W, out):
    """RODAS dense output at s in [0, 1] of the last step: y0 + s (d1 + (1 - s) (d2 + s d3)), the
    rows W[DN:DN + 4] (y0 the state at the step's start)."""
    for i in range(out.shape[0]):
        out[i] = W[DN, i] + s * (W[DN + 1, i] + (1.0 - s) * (W[DN + 2, i] + s * W[DN + 3, i]))


# the rows of the work array W (rows, n): vectors, then the Jacobian, the matrix, the stages
F0, F1, FT, FX, XN, XI, DN = 0, 1, 2, 3, 4, 5, 6  # DN: the four rows of the dense output
JAC = DN + 4


def workspace(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arrays a run's steps work in (allocated once, by the caller: the compiled path
    allocates nothing): W (rows of n; see F0 ... JAC), the pivots, the zero-column mask."""
    return np.zeros((JAC + 2 * n + 6, n)), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_)


@jit(inline="always")
def jacobian(fun, data, t, x, f0, f1, atol, skip, jac):
    """``fun`` at (t, x) into ``f0``, and forward differences of it about there into ``jac``;
    columns with ``skip[j]`` are set to zero without evaluating. Returns the evaluations made.
    The generic ``jac`` of :func:`step` (``f1``: a work vector)."""
    n = x.shape[0]
    fun(t, x, data, f0)
    nfev = 1
    for j in range(n):
        if skip[j]:
            for i in range(n):
                jac[i, j] = 0.0
            continue
        nfev += 1
        xj = x[j]
        d = SQRT_EPS * max(abs(xj), 1e3 * atol[j])
        x[j] = xj + d
        fun(t, x, data, f1)
        x[j] = xj
        for i in range(n):
            jac[i, j] = (f1[i] - f0[i]) / d
    return nfev


@jit(inline="always")
def time_derivative(fun, data, t, x, f0, ft, fx):
    """df/dt by a forward difference into ``fx`` (for a right-hand side that depends on t)."""
    dt = SQRT_EPS * max(abs(t), 1e-3)
    fun(t + dt, x, data, ft)
    for i in range(x.shape[0]):
        fx[i] = (ft[i] - f0[i]) / dt


@jit(inline="always")
def _stages(fun, data, t, x, h, W, E, piv, K):
    """The six stages of one attempt; W[XN] holds the sixth stage's argument after."""
    n = x.shape[0]
    f0, f1, fx, xn = W[F0], W[F1], W[FX], W[XN]
    for s in range(6):
        if s == 0:
            for i in range(n):
                K[0, i] = f0[i] + h * D1 * fx[i]
        else:
            for i in range(n):
                acc = x[i]
                for m in range(s):
                    acc += STAGE_A[s, m] * K[m, i]
                xn[i] = acc
            fun(t + STAGE_C[s] * h, xn, data, f1)
            for i in range(n):
                acc = 0.0
                for m in range(s):
                    acc += STAGE_G[s, m] * K[m, i]
                K[s, i] = f1[i] + acc / h + h * STAGE_D[s] * fx[i]
        lu_solve(E, piv, K[s])


@jit(inline="always")
def _error(x, xn, K, atol, rtol):
    """Complete the solution ``xn`` and return its scaled RMS error (inf if not finite)."""
    n = x.shape[0]
    err = 0.0
    finite = True
    for i in range(n):
        xn[i] += K[5, i]
        sk = atol[i] + rtol * max(abs(x[i]), abs(xn[i]))
        err += (K[5, i] / sk) ** 2
        if not math.isfinite(xn[i]):
            finite = False
    err = math.sqrt(err / n)
    return err if (finite and math.isfinite(err)) else math.inf


@jit(inline="always")
def _accept(S, J, h, err, rejected):
    """The next step size after an accepted step (Gustafsson's predictive controller)."""
    fac_new = max(1.0 / FAC_MAX, min(1.0 / FAC_MIN, err**0.25 / SAFE))
    if J[J_NACC] >= 1:
        facgus = (S[S_HACC] / h) * (err**2 / S[S_ERRACC]) ** 0.25 / SAFE
        facgus = max(1.0 / FAC_MAX, min(1.0 / FAC_MIN, facgus))
        fac_new = max(fac_new, facgus)
    h_new = h / fac_new
    if rejected:
        h_new = min(h_new, h)  # no growth right after a rejection (as RODAS does)
    S[S_HACC] = h
    S[S_ERRACC] = max(1e-2, err)
    J[J_NACC] += 1
    J[J_NSTEP] += 1
    return h_new


@jit(inline="always")
def _retry(J, h, err):
    """The step size to retry with after a rejected step."""
    J[J_NREJ] += 1
    if J[J_NACC] == 0:
        return 0.1 * h  # first step too large: cut hard
    return h / max(1.0 / FAC_MAX, min(1.0 / FAC_MIN, err**0.25 / SAFE))


@jit(inline="always")
def _matrix(jac, h, E, piv):
    """LU of I / (h gamma) - J into E, piv; False if singular."""
    n = jac.shape[0]
    fac = 1.0 / (h * GAMMA)
    for i in range(n):
        for j in range(n):
            E[i, j] = -jac[i, j]
        E[i, i] += fac
    return lu(E, piv)


@jit(inline="always")
def _dense_coefficients(x, xn, K, W):
    for i in range(x.shape[0]):
        W[DN, i] = x[i]
        W[DN + 1, i] = xn[i] - x[i]
        W[DN + 2, i] = DD21 * K[0, i] + DD22 * K[1, i] + DD23 * K[2, i] + DD24 * K[3, i] + DD25 * K[4, i]
        W[DN + 3, i] = DD31 * K[0, i] + DD32 * K[1, i] + DD33 * K[2, i] + DD34 * K[3, i] + DD35 * K[4, i]


@jit(inline="always")
def step(fun, jac_fun, data, S, J, t, x, h, atol, rtol, skip, time_dependent, attempts, W, piv):
    """One accepted step from (t, x), trying ``h`` first: ``(outcome, h, attempts made)``.

    ``jac_fun`` gives the value at (t, x) and the Jacobian there (:func:`jacobian`, or an analytic
    one of its signature; see the module's docstring).

    On ``STEP_OK`` the solution at t + h is ``W[XN]``, its dense output :func:`dense` over
    ``W[DN:DN + 4]``, and ``S[S_H]`` the step to try next. ``attempts`` is how many attempts may
    still be made (``STEP_MAX_ATTEMPTS`` when none is left).
    """
    n = x.shape[0]
    f0, xn = W[F0], W[XN]
    jac, E, K = W[JAC : JAC + n], W[JAC + n : JAC + 2 * n], W[JAC + 2 * n : JAC + 2 * n + 6]
    J[J_NFEV] += jac_fun(fun, data, t, x, f0, W[F1], atol, skip, jac)  # f0 and the Jacobian
    if time_dependent:
        time_derivative(fun, data, t, x, f0, W[FT], W[FX])
        J[J_NFEV] += 1
    made = 0
    rejected = False
    while True:
        made += 1
        if made >= attempts:
            return STEP_MAX_ATTEMPTS, h, made
        if h < 1e-14 * max(1.0, abs(t)):
            return STEP_TOO_SMALL, h, made
        if not _matrix(jac, h, E, piv):
            h *= 0.5
            continue
        _stages(fun, data, t, x, h, W, E, piv, K)
        J[J_NFEV] += 5
        err = _error(x, xn, K, atol, rtol)
        if err == math.inf:
            J[J_NREJ] += 1
            h *= 0.25
            continue
        if err <= 1.0:
            S[S_H] = _accept(S, J, h, err, rejected)
            _dense_coefficients(x, xn, K, W)
            return STEP_OK, h, made
        rejected = True
        h = _retry(J, h, err)


@jit(inline="always")
def restart(S, J, h):
    """After a discontinuity (an event): forget the step history, try at most ``h`` next."""
    J[J_NACC] = 0
    S[S_H] = min(S[S_H], h)
