"""Restarted GMRES (Saad & Schultz; paper App. C) with Givens rotations.

Stops when ||b - A x||_2 <= tol * ||b||_2 (the paper's criterion, Sec. II D 2).
Returns (x, n_iterations, relative_residual); the caller decides what to do if
the tolerance was not reached -- it is never silent (see :mod:`.solver`).
"""
from __future__ import annotations

import numpy as np


def gmres(matvec, b, x0=None, tol=1e-4, restart=60, maxiter=600, final_residual=True, weights=False):
    """final_residual=False: when the Givens estimate meets tol, return it instead of
    recomputing b - A x (the caller checks the true residual itself).

    weights=True (needs x0 None): also return w, one weight per matvec call in call order,
    with x = sum_k w[k] v_k (v_k the k-th vector handed to ``matvec``; the residuals of a
    restart get weight 0): a caller that kept a linear image of each v_k has that of x."""
    if weights and x0 is not None:
        raise ValueError("gmres: weights=True needs x0=None")
    w_calls = []                 # weight of each matvec call so far
    if weights:
        inner = matvec

        def matvec(v):
            w_calls.append(0.0)
            return inner(v)
    b = np.asarray(b, float)
    bnorm = np.linalg.norm(b)
    n = b.size
    x = np.zeros(n) if x0 is None else np.array(x0, float, copy=True)
    if bnorm == 0.0:
        return (np.zeros(n), 0, 0.0) + ((np.zeros(0),) if weights else ())
    r = b - matvec(x) if x0 is not None else b.copy()
    beta = np.linalg.norm(r)
    it = 0
    if beta <= tol * bnorm:
        return (x, 0, beta / bnorm) + ((np.zeros(0),) if weights else ())
    m = min(restart, n)
    while it < maxiter:
        V = np.zeros((m + 1, n))
        H = np.zeros((m + 1, m))
        cs = np.zeros(m)
        sn = np.zeros(m)
        g = np.zeros(m + 1)
        g[0] = beta
        V[0] = r / beta
        k_done = 0
        first = len(w_calls)         # the call index of V[0] in this cycle
        for k in range(m):
            w = matvec(V[k])
            it += 1
            for i in range(k + 1):  # modified Gram-Schmidt (twice for stability)
                h = np.dot(V[i], w)
                H[i, k] = h
                w -= h * V[i]
            for i in range(k + 1):
                h = np.dot(V[i], w)
                H[i, k] += h
                w -= h * V[i]
            H[k + 1, k] = np.linalg.norm(w)
            if H[k + 1, k] > 0:
                V[k + 1] = w / H[k + 1, k]
            for i in range(k):
                t = cs[i] * H[i, k] + sn[i] * H[i + 1, k]
                H[i + 1, k] = -sn[i] * H[i, k] + cs[i] * H[i + 1, k]
                H[i, k] = t
            den = np.hypot(H[k, k], H[k + 1, k])
            cs[k] = H[k, k] / den if den > 0 else 1.0
            sn[k] = H[k + 1, k] / den if den > 0 else 0.0
            H[k, k] = den
            H[k + 1, k] = 0.0
            g[k + 1] = -sn[k] * g[k]
            g[k] = cs[k] * g[k]
            k_done = k + 1
            if abs(g[k + 1]) <= tol * bnorm or it >= maxiter or H[k, k] == 0.0:
                break
        y = np.linalg.solve(np.triu(H[:k_done, :k_done]), g[:k_done]) if k_done else np.zeros(0)
        x += V[:k_done].T @ y
        for k in range(k_done if weights else 0):
            w_calls[first + k] += y[k]
        if not final_residual and abs(g[k_done]) <= tol * bnorm:
            return (x, it, abs(g[k_done]) / bnorm) + ((np.array(w_calls),) if weights else ())
        r = b - matvec(x)
        beta = np.linalg.norm(r)
        if beta <= tol * bnorm:
            break
    return (x, it, beta / bnorm) + ((np.array(w_calls),) if weights else ())
