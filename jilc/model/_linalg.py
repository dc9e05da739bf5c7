"""Small fixed-size linear algebra on tuples of scalars, with structural zeros folded.

A vector is a tuple of 3 entries and a matrix a tuple of row tuples; every entry is
either a Python float (a compile-time constant, e.g. a robot parameter) or an array
of any (broadcastable) batch shape. Two consequences:

* The batch axis stays on every array, so each dynamics evaluation is plain
  elementwise arithmetic that XLA fuses into one loop over the batch (no tiny 3x3
  matmuls, no gathers, no stacking in the hot path).
* Arithmetic with constant 0 and 1 is folded while tracing (``mul(0.0, x) -> 0.0``):
  XLA cannot drop ``0 * x`` for floats (NaN semantics), but a robot whose axes are
  coordinate axes, whose links are axis-aligned and whose inertias are diagonal
  then costs a fraction of the generic arithmetic, and compiles much faster.
"""

from __future__ import annotations

from typing import Sequence, Tuple

import jax
import jax.numpy as jnp
import numpy as np

Vec = Tuple  # (x, y, z)
Mat = Tuple  # ((a00, a01, a02), (a10, ...), ...)


def is_const(x) -> bool:
    """A Python (or NumPy) scalar known while tracing."""
    return isinstance(x, (float, int))


def mul(a, b):
    if is_const(a):
        if a == 0.0:
            return 0.0
        if a == 1.0:
            return b
        if a == -1.0:
            return neg(b)
    if is_const(b):
        if b == 0.0:
            return 0.0
        if b == 1.0:
            return a
        if b == -1.0:
            return neg(a)
    return a * b


def add(a, b):
    if is_const(a) and a == 0.0:
        return b
    if is_const(b) and b == 0.0:
        return a
    return a + b


def sub(a, b):
    if is_const(b) and b == 0.0:
        return a
    if is_const(a) and a == 0.0:
        return neg(b)
    return a - b


def neg(a):
    return -a if not (is_const(a) and a == 0.0) else 0.0


def total(terms) -> object:
    """Sum with folding of zeros."""
    acc = 0.0
    for term in terms:
        acc = add(acc, term)
    return acc


def vadd(a: Vec, b: Vec) -> Vec:
    return tuple(add(x, y) for x, y in zip(a, b))


def vsub(a: Vec, b: Vec) -> Vec:
    return tuple(sub(x, y) for x, y in zip(a, b))


def scale(s, a: Vec) -> Vec:
    return tuple(mul(s, x) for x in a)


def dot(a: Vec, b: Vec):
    return total(mul(x, y) for x, y in zip(a, b))


def cross(a: Vec, b: Vec) -> Vec:
    return (
        sub(mul(a[1], b[2]), mul(a[2], b[1])),
        sub(mul(a[2], b[0]), mul(a[0], b[2])),
        sub(mul(a[0], b[1]), mul(a[1], b[0])),
    )


def matvec(m: Mat, v: Sequence) -> tuple:
    return tuple(dot(row, v) for row in m)


def matTvec(m: Mat, v: Sequence) -> tuple:
    return tuple(total(mul(m[i][j], v[i]) for i in range(len(v))) for j in range(len(m[0])))


def matmul(a: Mat, b: Mat) -> Mat:
    return tuple(
        tuple(total(mul(a[i][k], b[k][j]) for k in range(len(b))) for j in range(len(b[0])))
        for i in range(len(a))
    )


def rodrigues(e: Vec, c, s) -> Mat:
    """Rot(e, q) = cos q I + sin q [e]x + (1 - cos q) e e^T for a unit axis e.

    For a constant coordinate axis e = +-e_k the entry (k, k) is exactly 1 (the
    formula would compute c + (1 - c)), so the result is an elementary rotation
    that leaves constants along e_k constant: gravity along the first joint's axis
    then folds away in the frame of link 1 (see ``dynamics.chain_kinematics``).
    """
    k = sub(1.0, c)
    ex, ey, ez = e
    R = [
        [add(c, mul(k, mul(ex, ex))), sub(mul(k, mul(ex, ey)), mul(s, ez)), add(mul(k, mul(ex, ez)), mul(s, ey))],
        [add(mul(k, mul(ey, ex)), mul(s, ez)), add(c, mul(k, mul(ey, ey))), sub(mul(k, mul(ey, ez)), mul(s, ex))],
        [sub(mul(k, mul(ez, ex)), mul(s, ey)), add(mul(k, mul(ez, ey)), mul(s, ex)), add(c, mul(k, mul(ez, ez)))],
    ]
    if all(is_const(x) for x in e) and sorted(abs(float(x)) for x in e) == [0.0, 0.0, 1.0]:
        axis = [abs(float(x)) for x in e].index(1.0)
        R[axis][axis] = 1.0  # the other entries of row and column `axis` are folded zeros
    return tuple(tuple(row) for row in R)


def stack_vector(entries: Sequence) -> jnp.ndarray:
    """(n entries of shape S, or constants) -> float array of shape S + (n,)."""
    arrays = [jnp.asarray(x, dtype=jnp.result_type(float)) for x in entries]
    return jnp.stack(jnp.broadcast_arrays(*arrays), axis=-1)


def stack_matrix(rows: Sequence[Sequence]) -> jnp.ndarray:
    """n x n nested entries of shape S -> array of shape S + (n, n)."""
    flat = [x for row in rows for x in row]
    arrays = jnp.broadcast_arrays(*[jnp.asarray(x, dtype=jnp.result_type(float)) for x in flat])
    n = len(rows)
    return jnp.stack([jnp.stack(arrays[i * n:(i + 1) * n], axis=-1) for i in range(n)], axis=-2)


def unstack_vector(a, n: int) -> list:
    return [a[..., i] for i in range(n)]


def param(field, *idx):
    """One entry of a robot parameter: a Python float when the parameter is concrete and
    unbatched (so that structural zeros fold while tracing), else an array of the batch shape."""
    if isinstance(field, np.ndarray) and field.ndim == len(idx):
        return float(field[idx])
    return field[(Ellipsis,) + idx]


def as_list(x, n: int) -> list:
    """An array (..., n) (or array-like) as n arrays (...,)."""
    return unstack_vector(jnp.asarray(x), n)


def batch_shape(*xs) -> tuple:
    """The broadcast batch shape of arrays (..., n)."""
    return jnp.broadcast_shapes(*(jnp.shape(x)[:-1] for x in xs))


def broadcast_vector(entries, shape) -> jnp.ndarray:
    """Stack entries (arrays or folded constants) to shape + (n,)."""
    out = stack_vector(entries)
    return jnp.broadcast_to(out, shape + out.shape[-1:])


def spd_solve(A: Sequence[Sequence], b: Sequence) -> list:
    """Solve A x = b for a symmetric positive-definite A (nested entries, lower triangle read).

    n <= 3: the adjugate (Cramer's rule), one division and no square root. Besides
    being cheaper, this matters for XLA on CPU, which keeps every division and
    square root with several users out of its consumers' fusions (one extra kernel
    each, recomputing its inputs). Larger n: :func:`cholesky_solve`.
    """
    if len(b) > 3:
        return cholesky_solve(A, b)
    num, r = adjugate_solve(A, b)
    return [mul(x, r) for x in num]


def adjugate_solve(A: Sequence[Sequence], b: Sequence) -> tuple:
    """Cramer's rule for n <= 3 in two parts: x = num * r with num = adj(A) b and
    r = 1 / det A (lower triangle of A read): one division.

    Inside a fused engine stage the trial divides each num_i by det A instead
    (:func:`adjugate_parts`): r would be a division with several users, which
    XLA's CPU backend keeps out of its consumers' fusions.
    """
    num, det = adjugate_parts(A, b)
    return num, 1.0 / det


def adjugate_parts(A: Sequence[Sequence], b: Sequence) -> tuple:
    """(adj(A) b, det A) for n <= 3 (lower triangle of A read): x = adj(A) b / det A."""
    n = len(b)
    if n == 1:
        return [b[0]], A[0][0]
    if n == 2:
        a, c, d = A[0][0], A[1][0], A[1][1]
        return [sub(mul(d, b[0]), mul(c, b[1])), sub(mul(a, b[1]), mul(c, b[0]))], sub(mul(a, d), mul(c, c))
    if n != 3:
        raise ValueError(f"adjugate_parts: n must be 1, 2 or 3, got {n}")
    a, bb, c, d, e, f = A[0][0], A[1][0], A[2][0], A[1][1], A[2][1], A[2][2]
    c00 = sub(mul(d, f), mul(e, e))
    c01 = sub(mul(c, e), mul(bb, f))
    c02 = sub(mul(bb, e), mul(c, d))
    c11 = sub(mul(a, f), mul(c, c))
    c12 = sub(mul(bb, c), mul(a, e))
    c22 = sub(mul(a, d), mul(bb, bb))
    det = total([mul(a, c00), mul(bb, c01), mul(c, c02)])
    adj = ((c00, c01, c02), (c01, c11, c12), (c02, c12, c22))
    return [dot(row, b) for row in adj], det


def cholesky_solve(A: Sequence[Sequence], b: Sequence) -> list:
    """Solve A x = b for a symmetric positive-definite n x n A (nested entries).

    Unrolled Cholesky A = L L^T, then forward and back substitution; only the
    lower triangle of A is read. One square root and one division per row.
    """
    n = len(b)
    L = [[0.0] * n for _ in range(n)]
    inv_diag = [None] * n
    for i in range(n):
        for j in range(i + 1):
            acc = A[i][j]
            for k in range(j):
                acc = sub(acc, mul(L[i][k], L[j][k]))
            if i == j:
                d = jnp.sqrt(acc)
                L[i][i] = d
                inv_diag[i] = 1.0 / d
            else:
                L[i][j] = mul(acc, inv_diag[j])
    y = [None] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = sub(acc, mul(L[i][k], y[k]))
        y[i] = mul(acc, inv_diag[i])
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = sub(acc, mul(L[k][i], x[k]))
        x[i] = mul(acc, inv_diag[i])
    return x


def _tie_impl(xs):
    """Compute the arrays ``xs`` (all of one shape) in one multi-output fusion and
    materialise them.

    XLA's CPU backend has no multi-output loop fusion: every value consumed by
    several fusions is either recomputed in each of them (its whole producer
    graph, e.g. a chain's kinematics once per output entry) or becomes a fusion of
    its own. A variadic ``reduce`` is the one op whose fusion has several outputs,
    so the arrays go through an exact identity reduction: each is padded with a
    row of -0.0 (False, 0) along a new axis and summed (or-ed) over it. Shared
    subexpressions are then computed once per element, and the arrays are
    written to memory once. (``lax.optimization_barrier`` is removed on CPU before
    fusion; a ``lax.cond`` costs a control-flow call per use.)
    """
    ops, inits = [], []
    for x in xs:
        zero = jnp.array(False if x.dtype == jnp.bool_ else (-0.0 if jnp.issubdtype(x.dtype, jnp.floating) else 0), x.dtype)
        ops.append(jax.lax.pad(x[None], zero, [(0, 1, 0)] + [(0, 0, 0)] * x.ndim))
        inits.append(zero)

    def identity_sum(a, b):
        return tuple((x | y) if x.dtype == jnp.bool_ else x + y for x, y in zip(a, b))

    return list(jax.lax.reduce(ops, inits, identity_sum, (0,)))


@jax.custom_jvp
def _tie_arrays(xs):
    return _tie_impl(xs)


@_tie_arrays.defjvp
def _tie_jvp(primals, tangents):
    return _tie_arrays(*primals), tangents[0]  # an identity: tangents pass through


def tie(tree):
    """:func:`_tie_impl` on the array leaves of ``tree``, broadcast to one shape
    (constants pass through); differentiable (as the identity it is) and batchable."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    idx = [i for i, x in enumerate(leaves) if not is_const(x)]
    if not idx:
        return tree
    shape = jnp.broadcast_shapes(*(jnp.shape(leaves[i]) for i in idx))
    out = _tie_arrays([jnp.broadcast_to(leaves[i], shape) for i in idx])
    for i, x in zip(idx, out):
        leaves[i] = x
    return jax.tree_util.tree_unflatten(treedef, leaves)


def lower(M: Mat) -> list:
    """The lower triangle of a nested square matrix, row by row."""
    return [[M[i][j] for j in range(i + 1)] for i in range(len(M))]


def symmetric(low: Sequence[Sequence]) -> list:
    """The symmetric matrix whose lower triangle is ``low``."""
    n = len(low)
    return [[low[i][j] if j <= i else low[j][i] for j in range(n)] for i in range(n)]


# Cody-Waite split of pi/2 (Cephes' DP1..DP3 for pi/4, doubled): k * _PIO2[0] is exact
# for |k| < 2^29, so the reduced argument keeps full precision for |x| < ~1e8.
_PIO2 = (1.570796251296997070312, 7.549789415861596353e-8, 5.390302858158119053e-15)
# Cephes' minimax polynomials for sin and cos on [-pi/4, pi/4] (highest degree first).
_SIN = (1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6,
        -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1)
_COS = (-1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7,
        2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2)


def _horner(z, coefficients):
    acc = coefficients[0]
    for c in coefficients[1:]:
        acc = acc * z + c
    return acc


def sincos(x):
    """(cos x, sin x) elementwise, in plain arithmetic that XLA vectorises.

    XLA's CPU backend evaluates ``sin`` and ``cos`` of float64 one element at a
    time (about 7.5 ns each here, against 0.7 ns for ``exp``), which made them the
    largest cost of a dynamics evaluation. This shares one range reduction between
    both: x = k pi/2 + r with |r| <= pi/4 (three-part Cody-Waite), Cephes'
    polynomials for sin r and cos r, then the quadrant k mod 4 swaps and negates.
    Accurate to about 1 ulp of max(1, |x|) * eps for |x| < 1e8 (tested against
    NumPy); inf and NaN give NaN.
    """
    x = jnp.asarray(x)
    k = jnp.round(x * (2.0 / 3.141592653589793))
    r = ((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]
    z = r * r
    s = r + r * (z * _horner(z, _SIN))
    c = (1.0 - 0.5 * z) + (z * z) * _horner(z, _COS)
    m = k - 4.0 * jnp.floor(0.25 * k)  # k mod 4, exactly, in 0 .. 3
    swap = (m == 1.0) | (m == 3.0)
    sin = jnp.where(swap, c, s)
    cos = jnp.where(swap, s, c)
    sin = jnp.where(m >= 2.0, -sin, sin)
    cos = jnp.where((m == 1.0) | (m == 2.0), -cos, cos)
    return cos, sin


# fdlibm's e_log.c: the minimax polynomial of log(1 + f) on [sqrt(2)/2 - 1, sqrt(2) - 1]
# in s = f / (2 + f), and ln 2 split so that k ln2_hi is exact.
_LG = (6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01, 2.222219843214978396e-01,
       1.818357216161805012e-01, 1.531383769920937332e-01, 1.479819860511658591e-01)
_LN2 = (6.93147180369123816490e-01, 1.90821492927058770002e-10)


def log(x):
    """ln x elementwise for float64 x positive, finite and normal, in plain arithmetic
    that XLA vectorises (its CPU backend calls libm's ``log`` one element at a time).
    x = 2^k m with m in [sqrt(2)/2, sqrt(2)) from the bits, then fdlibm's polynomial:
    within 1 ulp of NumPy (tested). Other dtypes take ``jnp.log`` (XLA's float32 log
    is its own vectorised polynomial)."""
    x = jnp.asarray(x)
    if x.dtype != jnp.float64:
        return jnp.log(x)
    bits = jax.lax.bitcast_convert_type(x, jnp.int64)
    m = jax.lax.bitcast_convert_type((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000, jnp.float64)  # [1, 2)
    big = (m > 1.4142135623730951).astype(jnp.float64)  # then m / 2 (exact) and k + 1
    k = ((bits >> 52) - 1023).astype(jnp.float64) + big
    f = m * (1.0 - 0.5 * big) - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    R = z * (_LG[0] + w * (_LG[2] + w * (_LG[4] + w * _LG[6]))) + w * (_LG[1] + w * (_LG[3] + w * _LG[5]))
    half = 0.5 * f * f
    return k * _LN2[0] - ((half - (s * (half + R) + k * _LN2[1])) - f)


@jax.custom_jvp
def sincos_of_time(t):
    """(cos t, sin t) for the signals of time (references, disturbances), with the exact
    derivatives (d cos = -sin dt, d sin = cos dt: an output disturbance's eta' and eta''
    come from forward mode). For a scalar t (one stage time of a trial) XLA's CPU
    backend calls libm's sincos, so a scalar takes :func:`sincos`'s inline polynomials;
    for an array (a pipelined step's trials, each at its own time) XLA's own vectorised
    sin and cos are faster than they are (docs/performance.md, "sin and cos as polynomials")."""
    if jnp.ndim(t) == 0:
        return sincos(t)
    return jnp.cos(t), jnp.sin(t)


@sincos_of_time.defjvp
def _sincos_of_time_jvp(primals, tangents):
    (t,), (dt,) = primals, tangents
    c, s = sincos_of_time(t)
    return (c, s), (-s * dt, c * dt)
