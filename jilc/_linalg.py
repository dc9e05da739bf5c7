"""Small fixed-size linear algebra on tuples of arrays.

A vector is a tuple of 3 arrays and a matrix a tuple of row tuples; every entry is
an array of any (broadcastable) batch shape. Writing the chain's algebra this way
keeps the batch axis on every array and turns each dynamics evaluation into pure
elementwise arithmetic, which XLA fuses into a single loop over the batch (no
tiny 3x3 matmuls, no gathers, no stacking inside the hot path).
"""

from __future__ import annotations

from typing import Sequence, Tuple

import jax.numpy as jnp

Vec = Tuple  # (x, y, z), each an array
Mat = Tuple  # ((a00, a01, a02), (a10, ...), ...)


def vec(a, axis_index=None) -> Vec:
    """Split the last axis (length 3) of ``a`` into a tuple of arrays."""
    return (a[..., 0], a[..., 1], a[..., 2])


def add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(s, a: Vec) -> Vec:
    return (s * a[0], s * a[1], s * a[2])


def dot(a: Vec, b: Vec):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec, b: Vec) -> Vec:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def matvec(m: Mat, v: Vec) -> Vec:
    return tuple(row[0] * v[0] + row[1] * v[1] + row[2] * v[2] for row in m)


def matTvec(m: Mat, v: Vec) -> Vec:
    return tuple(m[0][j] * v[0] + m[1][j] * v[1] + m[2][j] * v[2] for j in range(3))


def matmul(a: Mat, b: Mat) -> Mat:
    return tuple(
        tuple(a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3))
        for i in range(3)
    )


def rodrigues(e: Vec, c, s) -> Mat:
    """Rot(e, q) = cos q I + sin q [e]x + (1 - cos q) e e^T for a unit axis e."""
    k = 1.0 - c
    ex, ey, ez = e
    return (
        (c + k * ex * ex, k * ex * ey - s * ez, k * ex * ez + s * ey),
        (k * ey * ex + s * ez, c + k * ey * ey, k * ey * ez - s * ex),
        (k * ez * ex - s * ey, k * ez * ey + s * ex, c + k * ez * ez),
    )


def stack_vector(entries: Sequence) -> jnp.ndarray:
    """(n entries of shape S) -> array of shape S + (n,)."""
    return jnp.stack(jnp.broadcast_arrays(*entries), axis=-1)


def stack_matrix(rows: Sequence[Sequence]) -> jnp.ndarray:
    """n x n nested entries of shape S -> array of shape S + (n, n)."""
    return jnp.stack([stack_vector(row) for row in rows], axis=-2)


def unstack_vector(a, n: int) -> list:
    return [a[..., i] for i in range(n)]


def unstack_matrix(a, n: int) -> list:
    return [[a[..., i, j] for j in range(n)] for i in range(n)]


def cholesky_solve(A: Sequence[Sequence], b: Sequence) -> list:
    """Solve A x = b for a symmetric positive-definite n x n A (nested entries).

    Unrolled Cholesky A = L L^T, then forward and back substitution; only the
    lower triangle of A is read. One square root and one division per row.
    """
    n = len(b)
    L = [[None] * n for _ in range(n)]
    inv_diag = [None] * n
    for i in range(n):
        for j in range(i + 1):
            acc = A[i][j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k]
            if i == j:
                d = jnp.sqrt(acc)
                L[i][i] = d
                inv_diag[i] = 1.0 / d
            else:
                L[i][j] = acc * inv_diag[j]
    y = [None] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - L[i][k] * y[k]
        y[i] = acc * inv_diag[i]
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc * inv_diag[i]
    return x
