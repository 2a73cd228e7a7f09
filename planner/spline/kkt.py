"""Equality-constrained least squares on a banded normal matrix, solved as one banded system.

The fit (S) and the quintic polish both minimise  1/2 x^T A x - rhs^T x  subject to  C x = g,
with A (n, n) symmetric positive definite of bandwidth k (a B-spline's normal matrix) and C
(r, n) sparse, every row touching a few consecutive columns (the spline's value or derivative
at one parameter: degree + 1 coefficients). The solution solves the KKT system

    [A  C^T] [x ]   [rhs]
    [C   0 ] [mu] = [ g ]

Ordered with every multiplier right after the middle column of its row's support, this matrix
is banded as well, of bandwidth k plus the number of multipliers inside any stretch of a row's
support (k + 1 or k + 2 for key points a cell or more apart). One banded LU factorisation
with partial pivoting (LAPACK gbtrf) then solves it in O((n + r) w^2) time and O((n + r) w)
memory (w the bandwidth), where the Schur complement C A^-1 C^T needs the dense (n, r) matrix
A^-1 C^T and (r, r) products: quadratic in the key points and in their product with the path.
Each row of C and its multiplier are scaled to A's diagonal over the row's support, so that
partial pivoting compares like with like; one step of iterative refinement follows (the data
weights span many decades).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dgbtrf, dgbtrs

__all__ = ["solve_constrained"]


def _positions(n: int, place: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions in the interleaved order of the n unknowns (n,) and of the r multipliers (r,),
    multiplier q right after unknown place[q] (place sorted, ties in order)."""
    r = place.size
    pos_x = np.arange(n) + np.searchsorted(place, np.arange(n), side="left")
    pos_mu = place + 1 + np.arange(r)
    return pos_x, pos_mu


def _kkt_entries(ab: np.ndarray, C: sparse.coo_matrix, scale: np.ndarray, pos_x: np.ndarray,
                 pos_mu: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, values) of the whole KKT matrix in the interleaved order: A from its upper
    band ab (k + 1, n), C (r, n) with row q scaled by scale[q] (both triangles), and -delta on
    the multipliers' diagonal."""
    k, n = ab.shape[0] - 1, ab.shape[1]
    rows, cols, vals = [], [], []
    for d in range(k + 1):
        i = np.arange(n - d)
        rows.append(pos_x[i])
        cols.append(pos_x[i + d])
        vals.append(ab[k - d, d:])
        if d:
            rows.append(pos_x[i + d])
            cols.append(pos_x[i])
            vals.append(ab[k - d, d:])
    cv = C.data * scale[C.row]
    rows += [pos_mu[C.row], pos_x[C.col]]
    cols += [pos_x[C.col], pos_mu[C.row]]
    vals += [cv, cv]
    if delta:
        rows.append(pos_mu)
        cols.append(pos_mu)
        vals.append(np.full(pos_mu.size, -delta))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)


def solve_constrained(ab: np.ndarray, rhs: np.ndarray, C: sparse.spmatrix, g: np.ndarray,
                      delta: float = 0.0) -> np.ndarray:
    """x (n, p) minimising 1/2 x^T A x - rhs^T x subject to C x = g (the module docstring).

    ab (k + 1, n): the upper band of A (LAPACK's upper storage, A[i, j] at ab[k + i - j, j]);
    rhs (n, p); C (r, n) sparse, each row's nonzeros a few consecutive columns; g (r, p).
    delta > 0 relaxes the constraints into the penalty |C' x - g'|^2 / (2 delta) of the scaled
    rows C', g' (for constraints that contradict one another). Raises LinAlgError when the
    system is singular (contradicting or repeated constraints, delta 0)."""
    n = ab.shape[1]
    C = sparse.coo_matrix(C)
    r = C.shape[0]
    rhs = np.asarray(rhs, dtype=float)
    if r == 0:
        raise ValueError("solve_constrained needs at least one constraint")
    lo = np.full(r, n, dtype=np.int64)
    hi = np.full(r, -1, dtype=np.int64)
    np.minimum.at(lo, C.row, C.col)
    np.maximum.at(hi, C.row, C.col)
    if np.any(hi < 0):
        raise LinAlgError("a constraint touches no unknown")
    # scale row q to A's largest diagonal entry over its support
    diag = np.abs(ab[-1])
    peak = np.zeros(r)
    np.maximum.at(peak, C.row, diag[C.col])
    row_max = np.zeros(r)
    np.maximum.at(row_max, C.row, np.abs(C.data))
    scale = np.where((peak > 0) & (row_max > 0), peak / np.where(row_max > 0, row_max, 1.0), 1.0)
    order = np.argsort((lo + hi) // 2, kind="stable")
    inv = np.empty(r, dtype=np.int64)
    inv[order] = np.arange(r)
    C = sparse.coo_matrix((C.data, (inv[C.row], C.col)), shape=C.shape)
    scale = scale[order]
    pos_x, pos_mu = _positions(n, ((lo + hi) // 2)[order])
    ri, ci, vi = _kkt_entries(ab, C, scale, pos_x, pos_mu, delta * float(np.max(diag)))
    N = n + r
    w = int(np.max(np.abs(ri - ci)))
    band = np.zeros((3 * w + 1, N))
    band[2 * w + ri - ci, ci] = vi
    lu, piv, info = dgbtrf(band, w, w, overwrite_ab=1)
    if info != 0:
        raise LinAlgError(f"the constrained system is singular (gbtrf info {info})")
    b = np.zeros((N, rhs.shape[1]))
    b[pos_x] = rhs
    b[pos_mu] = scale[:, None] * np.asarray(g, dtype=float)[order]
    z, info = dgbtrs(lu, w, w, b, piv)
    K = sparse.csr_matrix((vi, (ri, ci)), shape=(N, N))
    dz, info = dgbtrs(lu, w, w, b - K @ z, piv)  # one step of iterative refinement
    z = z + dz
    if not np.all(np.isfinite(z)):
        raise LinAlgError("the constrained system is singular (non-finite solution)")
    return z[pos_x]
