"""Elastic shape distances between 3PRL curves: the square-root velocity (SRV) framework.

After Srivastava, Klassen, Joshi and Jermyn, "Shape analysis of elastic curves
in Euclidean spaces" (TPAMI 2011), as used for faces by Drira, Ben Amor,
Srivastava, Daoudi and Slama, "3D face recognition under expressions,
occlusions and pose variations" (TPAMI 2013).

A curve ``c : [0, 1] -> R^3`` is represented by its SRV function
``q(t) = c'(t) / sqrt(|c'(t)|)``.  Scaled to unit length, ``||q||_L2 = 1``:
curves live on the unit sphere of L2 (the *preshape* sphere, translation and
scale removed).  A reparametrization ``gamma`` acts by
``(q, gamma) = sqrt(gamma') q(gamma)`` and a rotation ``O`` by ``O q``; both
preserve the L2 norm, and the elastic shape distance is the geodesic distance
on the sphere after the best alignment::

    d(c1, c2) = arccos  max_{gamma, O}  < q1, sqrt(gamma') O q2(gamma) >

Public functions
----------------
``srv``                    the SRV function of one curve and its length
``elastic_distance``       the distance between two curves
``elastic_distances``      the distances between two aligned stacks of curves (the fast path)
``face_elastic_distance``  per-curve distances combined over the curves two faces share

Discretization (every choice, and why)
--------------------------------------
* **SRV.**  The curve is scaled to unit polygon length and differentiated by
  finite differences on the uniform parameter grid ``t_i = i / (T - 1)``
  (``np.gradient``: central inside, one-sided at the ends, as fdasrsf's
  ``curve_to_q``).  Closed curves are sampled at ``t_i = i / T`` without
  repeating the first sample, and differentiated by periodic central
  differences.  ``q`` is taken as the piecewise-linear interpolant of its
  samples and normalized to unit L2 norm *exactly* (the norm of a piecewise
  linear function has a closed form), so ``<q, q> = 1`` to rounding and
  ``d(c, c) = 0``.
* **Reparametrization: dynamic programming** (Srivastava et al. 2011,
  Section 4.2; the ``DynamicProgrammingQ2`` of fdasrsf).  ``gamma`` is a
  piecewise-linear increasing path through the nodes of the ``T x T`` grid of
  the two sampling grids, from ``(0, 0)`` to ``(1, 1)``; each step goes from node
  ``(i - k, j - l)`` to ``(i, j)`` with ``k, l`` coprime in ``1 .. neighbourhood``
  (slopes from ``1 / neighbourhood`` to ``neighbourhood``; the default 5 gives 19
  step directions, fdasrsf uses 7).  The DP maximizes the inner product
  ``<q1, (q2, gamma)>`` rather than minimizing ``|q1 - (q2, gamma)|^2``: the two
  are equivalent because ``|(q2, gamma)| = |q2|`` for every ``gamma``.  The
  integral over one step is computed **exactly** for the piecewise-linear
  ``q1, q2``: it is a fixed linear combination (a *stencil*, precomputed per
  step direction) of entries of the Gram matrix ``G = q1 q2^T``.  Hence:

  - the DP value is the true inner product of ``q1`` with ``(q2, gamma)`` for
    the returned ``gamma``, never above 1, so the distance is an upper bound
    of the continuous one, reached as the grid refines;
  - it is exactly symmetric in ``(c1, c2)`` for open curves without rotation
    (a step ``(k, l)`` of ``gamma`` is a step ``(l, k)`` of ``gamma^-1``, with the same
    exact integral), up to rounding.
* **Rotation** (``rotation=True``): alternate the DP with the closed-form
  best rotation of ``q2`` for the current ``gamma`` (Kabsch on the 3 x 3 cross
  covariance ``int q1 (q2, gamma)^T``, determinant +1, no reflection), starting
  from the best rotation for ``gamma = id``; ``rotation_iterations`` DP solves
  (default 3).  Each step cannot decrease the inner product; the best value
  reached is kept.  A local method: it finds the rotation when the curves are
  roughly aligned in parametrization (as radial curves of two faces are).
* **Closed curves** (``closed=True``): the starting point of ``c2`` is also
  searched: every ``seed_step``-th sample (default ``T // 8``, at least 1) as
  the seed, one DP each, then every sample within ``seed_step // 2`` of the best
  coarse seed; the best value is kept.  The resolution is one sample: a start
  half-way between two samples costs about ``pi / (2 T)`` rad at worst (our
  measured value is given in the tests).  Distances are taken on the
  preshape sphere; the closure constraint ``int q |q| = 0`` of the closed-curve
  shape space is not imposed (no projection, no path straightening), so for
  closed curves the value is the sphere distance, a lower bound of the
  closed-curve geodesic distance of Srivastava et al.
* **Speed.**  The DP runs in a numba-compiled kernel (about 0.1-0.2 ms per
  pair of 50-sample open curves on one core), batched over many pairs, when
  numba is installed (``pip install 'tprl[elastic]'``); otherwise in numpy,
  vectorized over rows of the grid and over the pairs of a batch (a log message
  says so).  Both give the same values.
"""

from __future__ import annotations

import functools
import logging
import math
from fractions import Fraction

import numpy as np

from .errors import TprlError

__all__ = [
    "DEFAULT_NEIGHBOURHOOD",
    "DEFAULT_ROTATION_ITERATIONS",
    "COMBINE_RULES",
    "srv",
    "elastic_distance",
    "elastic_distances",
    "face_elastic_distance",
]

logger = logging.getLogger("tprl.elastic")

#: Largest step of the DP path along either axis: slopes of gamma from 1/5 to 5.
DEFAULT_NEIGHBOURHOOD = 5
#: DP solves alternated with the closed-form rotation when ``rotation=True``.
DEFAULT_ROTATION_ITERATIONS = 3
#: The ways :func:`face_elastic_distance` combines per-curve distances.
COMBINE_RULES = ("mean", "trimmed", "median")

_MIN_SAMPLES = 4
_TINY_SPEED = 1e-12  # |c'| below this (unit-length curve) counts as a stop: q = 0 there


# ---------------------------------------------------------------------------
# validation

def _check_curve_stack(curves, name: str, *, stack: bool) -> np.ndarray:
    """``curves`` as float64 (n, T, 3) (or (T, 3) when not ``stack``), or ValueError / TypeError."""
    arr = np.asarray(curves)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name} must be an array of numbers; got dtype {arr.dtype}")
    want = "(n_curves, T, 3)" if stack else "(T, 3)"
    ndim = 3 if stack else 2
    if arr.ndim != ndim or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape {want}; got shape {arr.shape}")
    if arr.shape[-2] < _MIN_SAMPLES:
        raise ValueError(f"{name} must have at least {_MIN_SAMPLES} samples per curve; "
                         f"got shape {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.isfinite(arr).all():
        bad = np.unique(np.nonzero(~np.isfinite(arr))[0]) if arr.ndim == 3 else None
        where = "" if bad is None else f" (curves {bad[:10].tolist()})"
        raise ValueError(f"{name} has NaN or infinite values{where}")


def _check_closed_ends(arr: np.ndarray, name: str) -> None:
    repeated = np.all(arr[..., 0, :] == arr[..., -1, :], axis=-1)
    if np.any(repeated):
        raise ValueError(f"{name}: a closed curve is given without repeating its first sample, "
                         f"but the last sample equals the first; pass curve[:-1] (or "
                         f"curves[:, :-1]) instead")


def _check_options(*, grid, neighbourhood, rotation_iterations, seed_step) -> None:
    for key, value, low in (("grid", grid, _MIN_SAMPLES), ("neighbourhood", neighbourhood, 1),
                            ("rotation_iterations", rotation_iterations, 1), ("seed_step", seed_step, 1)):
        if value is None and key in ("grid", "seed_step"):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{key} must be an int; got {type(value).__name__} {value!r}")
        if value < low:
            raise ValueError(f"{key} must be >= {low}; got {value}")


# ---------------------------------------------------------------------------
# SRV functions

def _resample(curves: np.ndarray, size: int, closed: bool) -> np.ndarray:
    """Linear resampling of (n, T, 3) curves at ``size`` points of the same uniform parameter."""
    n, T, _ = curves.shape
    if size == T:
        return curves
    if closed:  # periodic: parameter i / T, the first sample repeated at t = 1
        ext = np.concatenate([curves, curves[:, :1]], axis=1)
        pos = np.arange(size) * (T / size)
    else:
        ext = curves
        pos = np.linspace(0.0, T - 1.0, size)
    lo = np.minimum(np.floor(pos).astype(np.int64), ext.shape[1] - 2)
    frac = (pos - lo)[None, :, None]
    return ext[:, lo] * (1.0 - frac) + ext[:, lo + 1] * frac


def _pl_norm2(q: np.ndarray, closed: bool) -> np.ndarray:
    """Exact squared L2 norm on [0, 1] of the piecewise-linear interpolants of (n, T, 3) samples."""
    a = q
    b = np.roll(q, -1, axis=1) if closed else q[:, 1:]
    if not closed:
        a = q[:, :-1]
    h = 1.0 / (q.shape[1] if closed else q.shape[1] - 1)
    return h / 3.0 * np.einsum("nti,nti->n", a, a + b) + h / 3.0 * np.einsum("nti,nti->n", b, b)


def _srv_batch(curves: np.ndarray, closed: bool):
    """SRV functions of trusted (n, T, 3) curves: q (n, T, 3) of unit L2 norm, lengths (n,).

    Raises :class:`TprlError` (with the curve indices) for curves of zero length.
    """
    n, T, _ = curves.shape
    if closed:
        seg = np.roll(curves, -1, axis=1) - curves
    else:
        seg = np.diff(curves, axis=1)
    length = np.linalg.norm(seg, axis=2).sum(axis=1)
    scale = np.max(np.abs(curves), axis=(1, 2)) + 1.0
    bad = ~(length > 1e-12 * scale)
    if np.any(bad):
        raise TprlError(f"curves of zero length (all samples at one point) cannot be compared: "
                        f"curve indices {np.nonzero(bad)[0][:10].tolist()}")
    unit = curves / length[:, None, None]
    if closed:
        v = (np.roll(unit, -1, axis=1) - np.roll(unit, 1, axis=1)) * (T / 2.0)
    else:
        v = np.gradient(unit, 1.0 / (T - 1), axis=1)
    speed = np.linalg.norm(v, axis=2, keepdims=True)
    root = np.sqrt(np.where(speed > _TINY_SPEED, speed, 1.0))
    q = np.where(speed > _TINY_SPEED, v / root, 0.0)
    norm2 = _pl_norm2(q, closed)
    q /= np.sqrt(norm2)[:, None, None]
    return q, length


def srv(curve, *, closed: bool = False):
    """The square-root velocity function ``q = c' / sqrt(|c'|)`` of a curve scaled to unit length.

    Parameters
    ----------
    curve : (T, 3) float64
        Samples ``c(t_i)`` on a uniform parameter grid, ``T >= 4``: ``t_i = i / (T - 1)``
        for an open curve; ``t_i = i / T`` for a closed one, without repeating the
        first sample.
    closed : bool, optional
        Periodic finite differences (and a closing segment in the length).

    Returns
    -------
    q : (T, 3) float64
        The SRV function of ``curve / length`` at the samples (finite differences,
        ``np.gradient`` for open curves), normalized so that its piecewise-linear
        interpolant has L2 norm exactly 1 on [0, 1] (the discrete derivative gives a
        norm of 1 only up to O(1/T^2)).
    length : float
        The polygon length of ``curve`` (closing segment included when ``closed``).

    Raises
    ------
    ValueError
        Wrong shape, fewer than 4 samples, non-finite values, or (closed) a repeated first sample.
    TprlError
        A curve of zero length.

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 5)
    >>> q, length = srv(np.stack([2 * t, 0 * t, 0 * t], axis=1))
    >>> float(length), q[0].round(6).tolist()
    (2.0, [1.0, 0.0, 0.0])
    """
    arr = _check_curve_stack(curve, "curve", stack=False)
    _check_finite(arr, "curve")
    if closed:
        _check_closed_ends(arr, "curve")
    q, length = _srv_batch(arr[None], bool(closed))
    return q[0], float(length[0])


# ---------------------------------------------------------------------------
# the dynamic programming: stencils, numba kernel, numpy fallback

@functools.lru_cache(maxsize=16)
def _edge_stencils(neighbourhood: int):
    """Exact integrals of one DP step, as linear combinations of Gram-matrix entries.

    A step from node ``(i0, j0)`` to ``(i0 + k, j0 + l)`` (grid units) follows the
    segment ``t = i0 + k tau, s = j0 + l tau``, ``tau`` in [0, 1].  Its contribution
    to ``<q1, (q2, gamma)>`` is ``sqrt(k l h1 h2) int_0^1 <q1(t), q2(s)> d tau``.  Between
    consecutive crossings of grid lines both interpolants are linear in ``tau``, so the
    integrand is quadratic and Simpson's rule is exact.  The result is
    ``sqrt(h1 h2) * sum_s w_s G[i0 + dp_s, j0 + dr_s]``.

    Returns
    -------
    ek, el : (n_steps,) int64
        The step directions, simplest first (ties in the DP keep the first).
    start : (n_steps + 1,) int64
        Stencil ``e`` is entries ``start[e]:start[e + 1]``.
    dp, dr : (n_entries,) int64
        Row and column offsets of the Gram-matrix entries.
    w : (n_entries,) float64
        Their weights, ``sqrt(k l)`` included (``sqrt(h1 h2)`` is applied per call).
    """
    steps = sorted(((k, l) for k in range(1, neighbourhood + 1) for l in range(1, neighbourhood + 1)
                    if math.gcd(k, l) == 1), key=lambda kl: (kl[0] + kl[1], kl[0]))
    ek, el, start, dp, dr, w = [], [], [0], [], [], []
    for k, l in steps:
        taus = sorted({Fraction(m, k) for m in range(k + 1)} | {Fraction(m, l) for m in range(l + 1)})
        acc: dict = {}
        for a, b in zip(taus[:-1], taus[1:]):
            mid = (a + b) / 2
            p, r = math.floor(k * mid), math.floor(l * mid)
            for tau, simpson in ((a, 1), (mid, 4), (b, 1)):
                x, y = k * tau - p, l * tau - r
                weight = (b - a) * simpson / 6
                for key, bilinear in (((p, r), (1 - x) * (1 - y)), ((p, r + 1), (1 - x) * y),
                                      ((p + 1, r), x * (1 - y)), ((p + 1, r + 1), x * y)):
                    if bilinear:
                        acc[key] = acc.get(key, 0) + weight * bilinear
        ek.append(k)
        el.append(l)
        for (i, j), value in sorted(acc.items()):
            dp.append(i)
            dr.append(j)
            w.append(float(value) * math.sqrt(k * l))
        start.append(len(w))
    as_int = lambda x: np.asarray(x, dtype=np.int64)  # noqa: E731
    return as_int(ek), as_int(el), as_int(start), as_int(dp), as_int(dr), np.asarray(w, dtype=np.float64)


def _dp_kernel(G, q1, q2, ek, el, start, dp, dr, w, values, cross):
    """The DP over a batch (plain Python; compiled by numba in :func:`_compiled_kernel`).

    ``G`` (B, T1, T2), ``q1`` (B, T1, 3), ``q2`` (B, T2, 3); fills ``values`` (B,) with the
    best ``<q1, (q2, gamma)>`` and ``cross`` (B, 3, 3) with ``int q1 (q2, gamma)^T`` along
    the best path (``q2`` as passed, for the rotation step).  Two passes per pair, both
    with contiguous inner loops over ``j`` that the compiler vectorizes: the value of
    every step from every node (``W``), then the DP proper, row by row.
    """
    B, T1, T2 = G.shape
    n_steps = ek.shape[0]
    W = np.empty((n_steps, T1, T2))
    E = np.empty((T1, T2))
    back = np.empty((T1, T2), dtype=np.int64)
    for b in range(B):
        for e in range(n_steps):
            k = ek[e]
            l = el[e]
            W[e, :, :] = 0.0
            for s in range(start[e], start[e + 1]):
                ws = w[s]
                a = dp[s]
                c = dr[s]
                for i in range(T1 - k):
                    for j in range(T2 - l):
                        W[e, i, j] += ws * G[b, i + a, j + c]
        E[:, :] = -np.inf
        E[0, 0] = 0.0
        back[:, :] = -1
        for i in range(1, T1):
            for e in range(n_steps):
                k = ek[e]
                l = el[e]
                if k > i:
                    continue
                for j in range(l, T2):
                    cand = E[i - k, j - l] + W[e, i - k, j - l]
                    if cand > E[i, j]:
                        E[i, j] = cand
                        back[i, j] = e
        values[b] = E[T1 - 1, T2 - 1]
        cross[b, :, :] = 0.0
        i = T1 - 1
        j = T2 - 1
        while i > 0 and j > 0:
            e = back[i, j]
            pi = i - ek[e]
            pj = j - el[e]
            for s in range(start[e], start[e + 1]):
                for u in range(3):
                    for v in range(3):
                        cross[b, u, v] += w[s] * q1[b, pi + dp[s], u] * q2[b, pj + dr[s], v]
            i = pi
            j = pj


@functools.lru_cache(maxsize=1)
def _compiled_kernel():
    """The numba-compiled :func:`_dp_kernel`, or None (logged once) when numba is absent."""
    try:
        import numba
    except ImportError:
        logger.info("numba is not installed: tprl.elastic uses its numpy dynamic programming, "
                    "several times slower; pip install 'tprl[elastic]' for the compiled one")
        return None
    return numba.njit(cache=True, nogil=True)(_dp_kernel)


def _dp_numpy(G, q1, q2, ek, el, start, dp, dr, w):
    """The same DP as :func:`_dp_kernel` in numpy, vectorized over grid rows and the batch."""
    B, T1, T2 = G.shape
    steps = []
    for e in range(len(ek)):
        k, l = int(ek[e]), int(el[e])
        if k >= T1 or l >= T2:
            continue
        W = np.zeros((B, T1 - k, T2 - l))
        for s in range(start[e], start[e + 1]):
            W += w[s] * G[:, dp[s]:dp[s] + T1 - k, dr[s]:dr[s] + T2 - l]
        steps.append((e, k, l, W))
    E = np.full((B, T1, T2), -np.inf)
    E[:, 0, 0] = 0.0
    back = np.full((B, T1, T2), -1, dtype=np.int64)
    for i in range(1, T1):
        best = np.full((B, T2), -np.inf)
        arg = np.full((B, T2), -1, dtype=np.int64)
        for e, k, l, W in steps:
            if k > i:
                continue
            cand = E[:, i - k, :T2 - l] + W[:, i - k, :]
            better = cand > best[:, l:]
            best[:, l:] = np.where(better, cand, best[:, l:])
            arg[:, l:] = np.where(better, e, arg[:, l:])
        E[:, i] = best
        back[:, i] = arg
    values = E[:, T1 - 1, T2 - 1].copy()
    cross = np.zeros((B, 3, 3))
    for b in range(B):
        i, j = T1 - 1, T2 - 1
        while i > 0 and j > 0:
            e = back[b, i, j]
            pi, pj = i - ek[e], j - el[e]
            sl = slice(start[e], start[e + 1])
            cross[b] += np.einsum("s,su,sv->uv", w[sl], q1[b, pi + dp[sl]], q2[b, pj + dr[sl]])
            i, j = pi, pj
    return values, cross


def _solve_dp(G, q1, q2, h1, h2, neighbourhood, *, backend=None):
    """Best ``<q1, (q2, gamma)>`` (B,) and the cross covariance (B, 3, 3) along the best path.

    ``backend`` is ``"numba"``, ``"numpy"`` or None (numba when installed).
    """
    ek, el, start, dp, dr, w = _edge_stencils(neighbourhood)
    w = w * math.sqrt(h1 * h2)
    kernel = _compiled_kernel() if backend in (None, "numba") else None
    if backend == "numba" and kernel is None:
        raise RuntimeError("numba is not installed")
    G = np.ascontiguousarray(G)
    q1 = np.ascontiguousarray(q1)
    q2 = np.ascontiguousarray(q2)
    if kernel is None:
        values, cross = _dp_numpy(G, q1, q2, ek, el, start, dp, dr, w)
    else:
        values = np.empty(G.shape[0])
        cross = np.empty((G.shape[0], 3, 3))
        kernel(G, q1, q2, ek, el, start, dp, dr, w, values, cross)
    if not np.all(np.isfinite(values)):  # cannot happen on a square grid (the diagonal path)
        raise TprlError("the dynamic programming found no path to the end of the grid")
    return values, cross


# ---------------------------------------------------------------------------
# rotations and the alignment loops

def _best_rotation(cross: np.ndarray) -> np.ndarray:
    """Rotations (B, 3, 3) maximizing ``tr(R^T cross)`` (Kabsch on a cross covariance, det +1).

    Batched numpy SVD: :func:`tprl.distances.kabsch` and scipy's ``align_vectors`` take
    point sets, one pair at a time, while here the input is already the 3 x 3 matrix.
    """
    U, _, Vt = np.linalg.svd(cross)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    D = np.ones((cross.shape[0], 3))
    D[:, 2] = d
    return (U * D[:, None, :]) @ Vt


def _identity_cross(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """``int q1 q2^T`` (B, 3, 3) for gamma = id, exact for the piecewise-linear interpolants."""
    h = 1.0 / (q1.shape[1] - 1)
    a1, b1, a2, b2 = q1[:, :-1], q1[:, 1:], q2[:, :-1], q2[:, 1:]
    return h * (np.einsum("bti,btj->bij", a1, a2 + 0.5 * b2) + np.einsum("bti,btj->bij", b1, b2 + 0.5 * a2)) / 3.0


def _trace(R: np.ndarray, cross: np.ndarray) -> np.ndarray:
    return np.einsum("bij,bij->b", R, cross)


def _gram(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return np.matmul(q1, q2.transpose(0, 2, 1))


def _align(q1, q2, *, rotation, neighbourhood, rotation_iterations):
    """Best inner products (B,) of open-grid SRVs q1 (B, T1, 3) and q2 (B, T2, 3), rotations (B, 3, 3)."""
    h1, h2 = 1.0 / (q1.shape[1] - 1), 1.0 / (q2.shape[1] - 1)
    B = q1.shape[0]
    if not rotation:
        values, _ = _solve_dp(_gram(q1, q2), q1, q2, h1, h2, neighbourhood)
        return values, np.broadcast_to(np.eye(3), (B, 3, 3))
    cross = _identity_cross(q1, q2)
    R = _best_rotation(cross)
    best, best_R = _trace(R, cross), R
    for _ in range(rotation_iterations):
        values, cross = _solve_dp(_gram(q1, q2 @ R.transpose(0, 2, 1)), q1, q2, h1, h2, neighbourhood)
        better = values > best
        best, best_R = np.where(better, values, best), np.where(better[:, None, None], R, best_R)
        R = _best_rotation(cross)
        after = _trace(R, cross)
        better = after > best
        best, best_R = np.where(better, after, best), np.where(better[:, None, None], R, best_R)
    return best, best_R


def _shifted(q: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Closed SRVs (B, T, 3) started at sample ``shifts[b]``, with the seed repeated at the end: (B, T+1, 3)."""
    T = q.shape[1]
    idx = (np.arange(T + 1)[None, :] + shifts[:, None]) % T
    return q[np.arange(q.shape[0])[:, None], idx]


def _align_closed(q1, q2, *, rotation, neighbourhood, rotation_iterations, seed_step):
    """Best inner products (B,) of closed SRVs q1, q2 (B, T, 3), searching the seed of q2."""
    B, T, _ = q1.shape
    step = seed_step if seed_step is not None else max(1, T // 8)
    step = min(step, T)
    q1e = np.concatenate([q1, q1[:, :1]], axis=1)

    def evaluate(shifts):  # shifts (B, S) -> best values (B, S), one DP per seed (rotation for gamma = id)
        S = shifts.shape[1]
        a = np.repeat(q1e, S, axis=0)
        b = _shifted(np.repeat(q2, S, axis=0), shifts.reshape(-1))
        if rotation:
            R = _best_rotation(_identity_cross(a, b))
            b = b @ R.transpose(0, 2, 1)
        values, _ = _solve_dp(_gram(a, b), a, b, 1.0 / T, 1.0 / T, neighbourhood)
        return values.reshape(B, S)

    coarse = np.broadcast_to(np.arange(0, T, step), (B, len(range(0, T, step))))
    values = evaluate(coarse)
    best_shift = coarse[np.arange(B), np.argmax(values, axis=1)]
    best = values.max(axis=1)
    offsets = np.array([o for o in range(-(step // 2), step // 2 + 1) if o != 0 and o % step != 0])
    if offsets.size:
        fine = (best_shift[:, None] + offsets[None, :]) % T
        values = evaluate(fine)
        better = values.max(axis=1) > best
        best_shift = np.where(better, fine[np.arange(B), np.argmax(values, axis=1)], best_shift)
        best = np.maximum(best, values.max(axis=1))
    if rotation and rotation_iterations > 1:
        refined, _ = _align(q1e, _shifted(q2, best_shift), rotation=True, neighbourhood=neighbourhood,
                            rotation_iterations=rotation_iterations)
        best = np.maximum(best, refined)
    return best


def _distances(a: np.ndarray, b: np.ndarray, *, closed, rotation, grid, neighbourhood,
               rotation_iterations, seed_step) -> np.ndarray:
    """Elastic distances (n,) between trusted, finite curve stacks (n, Ta, 3) and (n, Tb, 3)."""
    size = grid if grid is not None else max(a.shape[1], b.shape[1])
    q1, _ = _srv_batch(_resample(a, size, closed), closed)
    q2, _ = _srv_batch(_resample(b, size, closed), closed)
    if closed:
        values = _align_closed(q1, q2, rotation=rotation, neighbourhood=neighbourhood,
                               rotation_iterations=rotation_iterations, seed_step=seed_step)
    else:
        values, _ = _align(q1, q2, rotation=rotation, neighbourhood=neighbourhood,
                           rotation_iterations=rotation_iterations)
    return np.arccos(np.clip(values, -1.0, 1.0))


# ---------------------------------------------------------------------------
# public distances

def elastic_distances(curves_a, curves_b, *, closed: bool = False, rotation: bool = False, grid=None,
                      neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
                      rotation_iterations: int = DEFAULT_ROTATION_ITERATIONS, seed_step=None):
    """Elastic shape distances between corresponding curves of two stacks (the batched fast path).

    Parameters
    ----------
    curves_a : (n, Ta, 3) float64
    curves_b : (n, Tb, 3) float64
        ``curves_a[i]`` is compared with ``curves_b[i]``; ``Ta, Tb >= 4``.  Sampling
        conventions as in :func:`srv`.
    closed : bool, optional
        Closed curves (level curves): the starting point is searched too.
    rotation : bool, optional
        Also optimize a rotation of each ``curves_b[i]``.
    grid : int, optional
        Number of samples per curve for the DP grid (``grid x grid`` nodes): both stacks
        are linearly resampled in their parameter to ``grid`` points first.  By default
        ``max(Ta, Tb)`` (no resampling when the sample counts agree).  The cost grows as
        ``grid**2``.
    neighbourhood : int, optional
        Largest DP step along either axis (slopes of gamma in ``[1/n, n]``).
    rotation_iterations : int, optional
        DP solves alternated with the best rotation, when ``rotation``.
    seed_step : int, optional
        Closed curves: the coarse seed search tries every ``seed_step``-th sample
        (default ``T // 8``), then every sample within ``seed_step // 2`` of the best.

    Returns
    -------
    (n,) float64
        ``arccos`` of the best inner product, in radians, in ``[0, pi]``.

    Raises
    ------
    ValueError, TypeError
        Bad shapes, fewer than 4 samples, non-finite values, bad options.
    TprlError
        A curve of zero length.

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 30)[:, None]
    >>> c = np.hstack([t, t ** 2, 0 * t])
    >>> elastic_distances(np.stack([c, c]), np.stack([c, 3 * c + 1])).round(8).tolist()
    [0.0, 0.0]
    """
    a = _check_curve_stack(curves_a, "curves_a", stack=True)
    b = _check_curve_stack(curves_b, "curves_b", stack=True)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"curves_a and curves_b must hold the same number of curves; "
                         f"got shapes {a.shape} and {b.shape}")
    _check_options(grid=grid, neighbourhood=neighbourhood, rotation_iterations=rotation_iterations,
                   seed_step=seed_step)
    _check_finite(a, "curves_a")
    _check_finite(b, "curves_b")
    if closed:
        _check_closed_ends(a, "curves_a")
        _check_closed_ends(b, "curves_b")
    if a.shape[0] == 0:
        return np.zeros(0)
    return _distances(a, b, closed=bool(closed), rotation=bool(rotation), grid=grid,
                      neighbourhood=int(neighbourhood), rotation_iterations=int(rotation_iterations),
                      seed_step=seed_step)


def elastic_distance(c1, c2, *, closed: bool = False, rotation: bool = False, grid=None,
                     neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
                     rotation_iterations: int = DEFAULT_ROTATION_ITERATIONS, seed_step=None) -> float:
    """The elastic shape distance between two curves: ``arccos <q1, (q2, gamma*)>`` on the preshape sphere.

    ``q1, q2`` are the unit-norm SRV functions (:func:`srv`) and ``gamma*`` the best
    reparametrization of ``c2`` found by dynamic programming; with ``rotation``, also the
    best rotation; for ``closed`` curves, also the best starting point.  Invariant to
    translation and scale of either curve; see the module notes for the discretization.

    Parameters
    ----------
    c1, c2 : (T1, 3), (T2, 3) float64
        Open curves (radial curves, from the face centre outwards) or closed ones (level
        curves, without repeating the first sample); ``T >= 4``.
    closed, rotation, grid, neighbourhood, rotation_iterations, seed_step
        As in :func:`elastic_distances`.

    Returns
    -------
    float
        The distance in radians, in ``[0, pi]``.  Symmetric to rounding for open curves
        without rotation; with rotation or closed curves, to about 1e-2 (the alternation
        and the seed grid are not symmetric).

    Raises
    ------
    ValueError, TypeError
        Bad shapes, fewer than 4 samples, non-finite values, bad options.
    TprlError
        A curve of zero length.

    Examples
    --------
    >>> s = np.linspace(0.0, np.pi, 40)
    >>> arc = np.stack([np.cos(s), np.sin(s), 0 * s], axis=1)
    >>> line = np.stack([s, 0 * s, 0 * s], axis=1)
    >>> round(elastic_distance(arc, 10 * arc + 5), 8)
    0.0
    >>> round(elastic_distance(arc, line), 2)
    0.91
    """
    a = _check_curve_stack(c1, "c1", stack=False)
    b = _check_curve_stack(c2, "c2", stack=False)
    _check_options(grid=grid, neighbourhood=neighbourhood, rotation_iterations=rotation_iterations,
                   seed_step=seed_step)
    _check_finite(a, "c1")
    _check_finite(b, "c2")
    if closed:
        _check_closed_ends(a, "c1")
        _check_closed_ends(b, "c2")
    return float(_distances(a[None], b[None], closed=bool(closed), rotation=bool(rotation), grid=grid,
                            neighbourhood=int(neighbourhood), rotation_iterations=int(rotation_iterations),
                            seed_step=seed_step)[0])


def _combine(d: np.ndarray, combine: str, trim: float) -> float:
    if combine == "mean":
        return float(np.mean(d))
    if combine == "median":
        return float(np.median(d))
    keep = d.size - int(math.floor(trim * d.size))
    return float(np.mean(np.sort(d)[:max(1, keep)]))


def _check_mask(mask, n: int, name: str) -> np.ndarray:
    if mask is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(mask)
    if m.dtype != bool:
        raise TypeError(f"{name} must be a boolean array; got dtype {m.dtype}")
    if m.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), one flag per curve; got shape {m.shape}")
    return m


def face_elastic_distance(curves_a, curves_b, mask_a=None, mask_b=None, *, combine: str = "mean",
                          trim: float = 0.1, closed: bool = False, rotation: bool = False, grid=None,
                          neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
                          rotation_iterations: int = DEFAULT_ROTATION_ITERATIONS, seed_step=None) -> float:
    """Distance between two faces: per-curve elastic distances combined over the curves both have.

    Curve ``i`` of face a is compared with curve ``i`` of face b (the radial curves of
    the same angle, or the level curves of the same level), for the ``i`` usable in both.

    Parameters
    ----------
    curves_a : (n_curves, Ta, 3) float64
    curves_b : (n_curves, Tb, 3) float64
        The curves of the two faces; unusable curves may hold NaN.
    mask_a, mask_b : (n_curves,) bool, optional
        Which curves are usable (default: all).  Curves marked usable must be finite.
    combine : {"mean", "trimmed", "median"}
        ``"trimmed"``: the mean after dropping the ``floor(trim * n)`` largest of the
        ``n`` distances (at least one is kept), which discounts curves spoiled by an
        expression or an occlusion (Drira et al. weigh curves for the same reason).
    trim : float, optional
        Fraction in ``[0, 1)`` dropped by ``"trimmed"``.
    closed, rotation, grid, neighbourhood, rotation_iterations, seed_step
        As in :func:`elastic_distances`.

    Returns
    -------
    float
        The combined distance, in radians.

    Raises
    ------
    ValueError, TypeError
        Bad shapes, masks or options; non-finite values in a usable curve.
    TprlError
        No curve is usable in both faces, or a usable curve has zero length.

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 20)[:, None]
    >>> a = np.stack([np.hstack([t, k * t ** 2, 0 * t]) for k in (0.5, 1.0, 2.0)])
    >>> b = a.copy()
    >>> b[2] = np.nan
    >>> face_elastic_distance(a, b, mask_b=np.array([True, True, False]))
    0.0
    """
    a = _check_curve_stack(curves_a, "curves_a", stack=True)
    b = _check_curve_stack(curves_b, "curves_b", stack=True)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"curves_a and curves_b must hold the same number of curves; "
                         f"got shapes {a.shape} and {b.shape}")
    if not isinstance(combine, str) or combine not in COMBINE_RULES:
        raise ValueError(f"combine must be one of {COMBINE_RULES}; got {combine!r}")
    if isinstance(trim, bool) or not isinstance(trim, (int, float, np.integer, np.floating)):
        raise TypeError(f"trim must be a number; got {type(trim).__name__}")
    if not 0.0 <= float(trim) < 1.0:
        raise ValueError(f"trim must be in [0, 1); got {trim}")
    _check_options(grid=grid, neighbourhood=neighbourhood, rotation_iterations=rotation_iterations,
                   seed_step=seed_step)
    both = _check_mask(mask_a, a.shape[0], "mask_a") & _check_mask(mask_b, b.shape[0], "mask_b")
    if not both.any():
        raise TprlError(f"no curve is usable in both faces ({int(_check_mask(mask_a, a.shape[0], 'mask_a').sum())} "
                        f"and {int(_check_mask(mask_b, b.shape[0], 'mask_b').sum())} usable of {a.shape[0]})")
    a, b = a[both], b[both]
    _check_finite(a, "curves_a (usable curves)")
    _check_finite(b, "curves_b (usable curves)")
    if closed:
        _check_closed_ends(a, "curves_a")
        _check_closed_ends(b, "curves_b")
    d = _distances(a, b, closed=bool(closed), rotation=bool(rotation), grid=grid,
                   neighbourhood=int(neighbourhood), rotation_iterations=int(rotation_iterations),
                   seed_step=seed_step)
    return _combine(d, combine, float(trim))
