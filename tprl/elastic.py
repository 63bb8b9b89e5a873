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
``elastic_alignment``      the distance between two open curves and the reparametrization that reaches it
``face_elastic_distance``  per-curve distances combined over the curves two faces share

Discretization and algorithm (every choice, and why)
----------------------------------------------------
* **SRV.**  The curve is scaled to unit polygon length and differentiated by
  finite differences on the uniform parameter grid ``t_i = i / (T - 1)``
  (``np.gradient``: central inside, one-sided at the ends, as fdasrsf's
  ``curve_to_q``).  Closed curves are sampled at ``t_i = i / T`` without
  repeating the first sample and differentiated by periodic central
  differences.  ``q`` is taken as the piecewise-linear (PL) interpolant of its
  samples and normalized to unit L2 norm *exactly* (the norm of a PL function
  has a closed form), so ``<q, q> = 1`` to rounding and ``d(c, c) = 0``.  Every
  inner product below is also exact for the PL ``q1, q2`` and a PL ``gamma``:
  each distance returned is the true ``arccos <q1, O (q2, gamma)>`` of an
  alignment that was found, i.e. an upper bound of the minimum over all
  alignments of the PL curves.
* **Reparametrization, stage 1: dynamic programming** (Srivastava et al. 2011,
  Section 4.2; fdasrsf's ``optimum_reparam_curve``).  ``gamma`` is a PL
  increasing path through the nodes of the ``T x T`` grid of the two sampling
  grids, from ``(0, 0)`` to ``(1, 1)``; each step goes from node ``(i - k, j - l)``
  to ``(i, j)`` with ``k, l`` coprime in ``1 .. neighbourhood`` (slopes from
  ``1/n`` to ``n``; the default ``n = 5`` gives 19 step directions, fdasrsf uses
  7).  The DP maximizes ``<q1, (q2, gamma)>``, which is minimizing
  ``|q1 - (q2, gamma)|^2`` since ``|(q2, gamma)| = |q2|``.  The integral over one
  step is exact: a fixed linear combination (a *stencil*, precomputed per step
  direction) of entries of the Gram matrix ``G = q1 q2^T``.  Nodes that no
  path with these slopes can visit are skipped.  The DP value is exactly
  symmetric in ``(q1, q2)`` (a step ``(k, l)`` of ``gamma`` is a step ``(l, k)`` of
  ``gamma^-1``, with the same integral).
* **Reparametrization, stage 2: Newton refinement** (``refine=True``, the
  default).  On a grid, ``gamma'`` only takes the slopes of the steps, so the DP
  alone leaves about 0.02-0.04 rad between a curve and a smooth
  reparametrization of itself, however fine the grid.  The DP path, sampled at
  every sample of ``q1``, is refined by Levenberg-Marquardt steps on the exact
  objective (closed forms of the integrals of PL functions: the gradient and the
  tridiagonal Hessian in the warp's nodes), taking only steps that increase
  it; this brings that gap down to the discretization error of the SRVs
  (measured: 2e-3 to 8e-3 at T = 50, half that at T = 100).  At most 8
  steps: curves that are close converge in 3-6.  On curves far apart the objective has many local
  optima (warps that pinch parts of a curve); there more steps gain little
  (0.01 rad from 8 to 15 steps) and make the value sensitive to
  rounding-level changes of the input (measured on 400 random pairs: at most
  4e-7 rad with 8 steps, 3e-4 with 15).  The refinement is run both ways,
  ``q2`` onto the nodes of ``q1`` and ``q1`` onto those of ``q2``
  (``<q2, (q1, g)> = <(q2, g^-1), q1>``), and the better is kept: the two can
  end in different local optima, and keeping the better makes the distance
  symmetric again.
* **Rotation** (``rotation=True``): the closed-form best rotation of ``q2`` for a
  given ``gamma`` (Kabsch on the 3 x 3 cross covariance ``int q1 (q2, gamma)^T``,
  determinant +1, no reflection), alternated with the reparametrization: first
  the rotation best for ``gamma = id``, then ``rotation_iterations`` DP solves
  (default 1) each followed by a rotation update, then the refinement
  alternated 3 times with a rotation update (both ways).  No step decreases
  the inner product; the best value reached is kept.  More DP solves changed
  the mean distance by less than 1e-3 in our measurements: the refinement
  rounds gain as much, at a fraction of the cost.  A local
  method: it finds the rotation when the curves are roughly aligned in
  parametrization (as corresponding curves of two faces are); the result is
  rotation-equivariant, so a rotated ``c2`` gives the same value to rounding.
* **Closed curves** (``closed=True``): the starting point is searched too, as
  in fdasrsf's ``find_rotation_and_seed_coord`` (which tries every 4th
  sample): every ``seed_step``-th sample of ``c2`` (default ``T // 8``, at least
  1) as the seed, one DP each (with rotation: the rotation best for
  ``gamma = id``, the seed scored after one rotation update), then the two
  samples beside the best; then the full alignment at the best seed, whose
  refinement also moves the seed continuously (the warp is periodic: a cyclic
  tridiagonal Newton system), so a start between two samples costs about
  1e-3 rad instead of ``2 pi delta / T``.  All of it runs both ways (seeds of
  ``c2`` against ``c1``, and of ``c1`` against ``c2``) and the better is kept: one
  way, a coarse seed grid misses the best basin now and then (measured on
  independent closed curves: 0.03 rad, 0.18 with rotation), and both ways
  the distance is symmetric by construction.  The distance is taken on the
  preshape sphere: the closure condition ``int q |q| = 0`` is not imposed (no
  projection, no path straightening), so for closed curves it is the sphere
  distance, a lower bound of the geodesic distance in the closed-curve shape
  space of Srivastava et al.
* **Symmetry.**  Exact to rounding for open curves without rotation and for
  closed curves; with rotation, open curves are symmetric to rounding when
  similar and within 0.01 when far apart (measured 8e-3: the refinement's
  local optima, see above).
* **Speed** (``benchmarks/bench_elastic.py``, 50 samples, one core).  The DP
  and the refinement run in numba-compiled kernels when numba is installed
  (``pip install 'tprl[elastic]'``), batched over all the pairs of a call
  (in chunks that bound the memory): about 4,200 pairs of open curves per
  second, 2,200 with rotation; 240 pairs of closed curves (2 x 11 DPs for the
  seed search), 200 with rotation.  Without numba the DP runs in numpy
  (vectorized over grid rows and the pairs) and the refinement as plain
  Python, about 100 times slower (45 pairs/s), with the same values; a log
  message says so.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .config.elastic import (COMBINE_RULES, DEFAULT_NEIGHBOURHOOD, DEFAULT_ROTATION_ITERATIONS, MIN_SAMPLES,
                             ElasticOptions, check_options)
from .distances import kabsch_rotation
from .errors import TprlError

__all__ = [
    "DEFAULT_NEIGHBOURHOOD",
    "DEFAULT_ROTATION_ITERATIONS",
    "COMBINE_RULES",
    "srv",
    "elastic_distance",
    "elastic_distances",
    "elastic_alignment",
    "ElasticAlignment",
    "face_elastic_distance",
]

logger = logging.getLogger("tprl.elastic")

_REFINE_ITERATIONS = 8  # Newton steps on the warp, at most (see the module notes)
_MIN_STEP = 1e-3  # shortest interval of a refined warp, in samples of q2 per sample of q1
_REFINED_ROTATIONS = 3  # rotation updates alternated with the refinement, when rotation=True
_CHUNK_NODES = 4_000_000  # DP nodes per batch (about 32 MB per Gram-sized array)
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
    if arr.shape[-2] < MIN_SAMPLES:
        raise ValueError(f"{name} must have at least {MIN_SAMPLES} samples per curve; "
                         f"got shape {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _check_curve_values(arr: np.ndarray, name: str, closed: bool) -> None:
    """Finite values, and (closed curves) no repeated first sample; ValueError naming the curves."""
    bad = ~np.isfinite(arr).all(axis=(-1, -2)) if arr.ndim == 3 else np.array([not np.isfinite(arr).all()])
    if bad.any():
        where = f" (curves {np.nonzero(bad)[0][:10].tolist()})" if arr.ndim == 3 else ""
        raise ValueError(f"{name} has NaN or infinite values{where}")
    if closed and np.any(np.all(arr[..., 0, :] == arr[..., -1, :], axis=-1)):
        raise ValueError(f"{name}: closed curves are given without repeating the first sample, but a "
                         f"last sample equals the first; pass curve[:-1] (or curves[:, :-1])")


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
    flat = ~(norm2 > 1e-24)
    if np.any(flat):  # e.g. a zigzag of period two samples: central differences cancel everywhere
        raise TprlError(f"the finite-difference velocity of curves {np.nonzero(flat)[0][:10].tolist()} "
                        f"vanishes at every sample; resample them more finely")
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
        A curve of zero length, or whose finite-difference velocity vanishes everywhere.

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 5)
    >>> q, length = srv(np.stack([2 * t, 0 * t, 0 * t], axis=1))
    >>> float(length), q[0].round(6).tolist()
    (2.0, [1.0, 0.0, 0.0])
    """
    arr = _check_curve_stack(curve, "curve", stack=False)
    if not isinstance(closed, (bool, np.bool_)):
        raise TypeError(f"closed must be a bool; got {type(closed).__name__} {closed!r}")
    _check_curve_values(arr, "curve", bool(closed))
    q, length = _srv_batch(arr[None], bool(closed))
    return q[0], float(length[0])


# ---------------------------------------------------------------------------
# compiled kernels: numba when installed, else the same functions run as Python

def _no_jit(func):
    return func


def _numba_jit():
    try:
        import numba
    except ImportError:
        logger.warning("numba is not installed: tprl.elastic runs its dynamic programming in numpy and "
                    "its warp refinement in Python, about 100 times slower; "
                    "pip install 'tprl[elastic]' for the compiled kernels")
        return _no_jit
    return numba.njit(cache=True, nogil=True)


_jit = _numba_jit()
#: True when the kernels below are compiled by numba.
_COMPILED = _jit is not _no_jit


# ---------------------------------------------------------------------------
# the dynamic programming: stencils, kernel, numpy fallback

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


@functools.lru_cache(maxsize=64)
def _useful_columns(T1: int, T2: int, neighbourhood: int):
    """Per grid row ``i``, the columns ``lo[i]..hi[i]`` a DP path can pass through.

    With steps of slope between ``1/n`` and ``n``, node ``(i, j)`` is reachable from
    ``(0, 0)`` iff ``i/n <= j <= n i``, and can reach the last node iff the same holds
    for the remaining ``(T1-1-i, T2-1-j)``; the other nodes (40% of the grid for
    ``n = 4``) cannot be on the optimal path and are skipped.
    """
    n = neighbourhood
    i = np.arange(T1)
    rest = T1 - 1 - i
    lo = np.maximum.reduce([-(-i // n), (T2 - 1) - n * rest, np.zeros(T1, dtype=np.int64)])
    hi = np.minimum.reduce([n * i, (T2 - 1) - (-(-rest // n)), np.full(T1, T2 - 1)])
    return lo.astype(np.int64), hi.astype(np.int64)


@_jit
def _dp_kernel(G, q1, q2, ek, el, start, dp, dr, w, lo, hi, values, cross, gamma):  # pragma: no cover
    """The DP over a batch of pairs.

    ``G`` (B, T1, T2), ``q1`` (B, T1, 3), ``q2`` (B, T2, 3); row ``i`` of the grid is
    searched for ``lo[i] <= j <= hi[i]`` only (:func:`_useful_columns`).  Fills
    ``values`` (B,) with the best ``<q1, (q2, gamma)>``, ``cross`` (B, 3, 3) with
    ``int q1 (q2, gamma)^T`` along the best path (``q2`` as passed, for the rotation
    step), and ``gamma`` (B, T1) with the path's q2 position (index units) at each
    sample of q1.  Two passes per pair, made of loops over contiguous row slices that
    the compiler vectorizes (3x faster than indexing the 3-D arrays): the value ``W``
    of every step from every node, then the DP proper, row by row (a row depends only
    on the rows above it).
    """
    B, T1, T2 = G.shape
    n_steps = ek.shape[0]
    W = np.zeros((n_steps, T1, T2))
    E = np.empty((T1, T2))
    back = np.empty((T1, T2), dtype=np.int64)
    for b in range(B):
        Gb = G[b]
        for e in range(n_steps):
            k = ek[e]
            l = el[e]
            We = W[e]
            for i in range(T1 - k):
                j0 = max(lo[i], lo[i + k] - l)
                n = min(hi[i], hi[i + k] - l) + 1 - j0
                if n <= 0:
                    continue
                row = We[i, j0:j0 + n]
                row[:] = 0.0
                for s in range(start[e], start[e + 1]):
                    ws = w[s]
                    g = Gb[i + dp[s], j0 + dr[s]:j0 + dr[s] + n]
                    for j in range(n):
                        row[j] += ws * g[j]
        E[:, :] = -np.inf
        E[0, 0] = 0.0
        back[:, :] = -1
        for i in range(1, T1):
            Ei = E[i]
            Bi = back[i]
            for e in range(n_steps):
                k = ek[e]
                l = el[e]
                if k > i:
                    continue
                j0 = max(lo[i], lo[i - k] + l)
                n = min(hi[i], hi[i - k] + l) + 1 - j0
                if n <= 0:
                    continue
                Ep = E[i - k, j0 - l:j0 - l + n]
                Wp = W[e, i - k, j0 - l:j0 - l + n]
                Et = Ei[j0:j0 + n]
                Bt = Bi[j0:j0 + n]
                for j in range(n):
                    cand = Ep[j] + Wp[j]
                    if cand > Et[j]:
                        Et[j] = cand
                        Bt[j] = e
        values[b] = E[T1 - 1, T2 - 1]
        _backtrack(back, q1[b], q2[b], ek, el, start, dp, dr, w, cross[b], gamma[b])


@_jit
def _backtrack(back, q1, q2, ek, el, start, dp, dr, w, cross, gamma):  # pragma: no cover
    """Follow the DP's back pointers from the last node: ``cross`` (3, 3) and ``gamma`` (T1,)."""
    T1, T2 = back.shape
    cross[:, :] = 0.0
    i = T1 - 1
    j = T2 - 1
    while i > 0 and j > 0:
        e = back[i, j]
        pi = i - ek[e]
        pj = j - el[e]
        for s in range(start[e], start[e + 1]):
            for u in range(3):
                for v in range(3):
                    cross[u, v] += w[s] * q1[pi + dp[s], u] * q2[pj + dr[s], v]
        for m in range(ek[e]):
            gamma[pi + m] = pj + el[e] * m / ek[e]
        i = pi
        j = pj
    gamma[0] = 0.0
    gamma[T1 - 1] = T2 - 1.0


def _dp_numpy(G, q1, q2, ek, el, start, dp, dr, w, values, cross, gamma):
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
    values[:] = E[:, T1 - 1, T2 - 1]
    for b in range(B):
        _backtrack(back[b], q1[b], q2[b], ek, el, start, dp, dr, w, cross[b], gamma[b])


def _solve_dp(G, q1, q2, neighbourhood, *, backend=None):
    """Best DP inner products (B,), cross covariances (B, 3, 3) and warps (B, T1) of a batch.

    ``G`` (B, T1, T2) = q1 q2'^T for the (possibly rotated) q2' the DP aligns; ``cross``
    is taken with the ``q2`` passed.  ``backend``: ``"compiled"``, ``"numpy"`` or None
    (compiled when numba is installed).
    """
    B, T1, T2 = G.shape
    ek, el, start, dp, dr, w = _edge_stencils(neighbourhood)
    w = w / math.sqrt((T1 - 1.0) * (T2 - 1.0))
    values = np.empty(B)
    cross = np.empty((B, 3, 3))
    gamma = np.empty((B, T1))
    args = (np.ascontiguousarray(G), np.ascontiguousarray(q1), np.ascontiguousarray(q2), ek, el, start, dp, dr, w)
    if backend == "compiled" or (backend is None and _COMPILED):
        lo, hi = _useful_columns(T1, T2, neighbourhood)
        _dp_kernel(*args, lo, hi, values, cross, gamma)
    else:
        _dp_numpy(*args, values, cross, gamma)
    if not np.all(np.isfinite(values)):  # cannot happen on a square grid (the diagonal path)
        raise TprlError("the dynamic programming found no path to the end of the grid")
    return values, cross, gamma


# ---------------------------------------------------------------------------
# the warp refinement: Newton steps on the DP path

@_jit
def _q2_point(Q, C0, C1, x, periodic, out):  # pragma: no cover
    """q2 (piecewise linear through the rows of Q), its slope and prefix integrals at x (index units).

    Fills out (4, 3): q2(x), q2'(x), P0(x) = int_0^x q2, P1(x) = int_0^x u q2(u) du, from
    the prefix sums C0, C1 at the samples.  With ``periodic``, Q[-1] == Q[0] and q2
    repeats with period L = len(Q) - 1 (P0, P1 continue over the periods).
    """
    L = Q.shape[0] - 1
    k = 0.0
    y = x
    if periodic:
        k = np.floor(x / L)
        y = x - k * L
    r = int(np.floor(y))
    if r > L - 1:
        r = L - 1
    if r < 0:
        r = 0
    t = y - r
    for u in range(3):
        d = Q[r + 1, u] - Q[r, u]
        p0 = C0[r, u] + t * Q[r, u] + 0.5 * t * t * d
        p1 = C1[r, u] + r * t * Q[r, u] + 0.5 * r * t * t * d + 0.5 * t * t * Q[r, u] + t * t * t * d / 3.0
        out[0, u] = Q[r, u] + t * d
        out[1, u] = d
        out[2, u] = k * C0[L, u] + p0
        out[3, u] = k * C1[L, u] + 0.5 * k * (k - 1.0) * L * C0[L, u] + p1 + k * L * p0


@_jit
def _interval(a, b, s0, s1, g0, g1, res):  # pragma: no cover
    """One piece of the warp: f = int_0^1 <a (1-tau) + b tau, sqrt(D) q2(g0 + D tau)> dtau, D = g1 - g0.

    ``a, b``: q1 at the two samples; ``s0, s1``: :func:`_q2_point` at g0, g1.  With
    A0 = int_{g0}^{g1} q2 and A1 = int_{g0}^{g1} (u - g0) q2(u) du (closed forms from the
    prefix integrals), f = <a, A0> D^(-1/2) + <b - a, A1> D^(-3/2), exactly.  Fills
    res = [f, f_0, f_1, f_00, f_01, f_11] (derivatives in g0 and g1).
    """
    D = g1 - g0
    alpha = 0.0
    beta = 0.0
    al0 = 0.0
    al1 = 0.0
    al00 = 0.0
    al11 = 0.0
    eq0 = 0.0
    eq1 = 0.0
    ed1 = 0.0
    eA0 = 0.0
    for u in range(3):
        e = b[u] - a[u]
        A0 = s1[2, u] - s0[2, u]
        A1 = s1[3, u] - s0[3, u] - g0 * A0
        alpha += a[u] * A0
        beta += e * A1
        al1 += a[u] * s1[0, u]
        al0 -= a[u] * s0[0, u]
        al11 += a[u] * s1[1, u]
        al00 -= a[u] * s0[1, u]
        eq0 += e * s0[0, u]
        eq1 += e * s1[0, u]
        ed1 += e * s1[1, u]
        eA0 += e * A0
    be1 = D * eq1
    be0 = -eA0
    r1 = 1.0 / np.sqrt(D)
    r3 = r1 / D
    r5 = r3 / D
    r7 = r5 / D
    pD = -0.5 * alpha * r3 - 1.5 * beta * r5
    paD = -0.5 * r3
    pbD = -1.5 * r5
    pDD = 0.75 * alpha * r5 + 3.75 * beta * r7
    res[0] = alpha * r1 + beta * r3
    res[1] = r1 * al0 + r3 * be0 - pD
    res[2] = r1 * al1 + r3 * be1 + pD
    res[3] = r1 * al00 + r3 * eq0 - 2.0 * paD * al0 - 2.0 * pbD * be0 + pDD
    res[4] = -r3 * eq1 + paD * (al0 - al1) + pbD * (be0 - be1) - pDD
    res[5] = r1 * al11 + r3 * (eq1 + D * ed1) + 2.0 * paD * al1 + 2.0 * pbD * be1 + pDD


@_jit
def _warp_value(q1, Q, C0, C1, g, periodic, pts, res, grad, diag, off):  # pragma: no cover
    """F(g) = sum of the pieces of the warp g (index units), its gradient and tridiagonal Hessian."""
    n = g.shape[0]
    for i in range(n):
        _q2_point(Q, C0, C1, g[i], periodic, pts[i])
        grad[i] = 0.0
        diag[i] = 0.0
        off[i] = 0.0
    F = 0.0
    for i in range(n - 1):
        _interval(q1[i], q1[i + 1], pts[i], pts[i + 1], g[i], g[i + 1], res)
        F += res[0]
        grad[i] += res[1]
        grad[i + 1] += res[2]
        diag[i] += res[3]
        diag[i + 1] += res[5]
        off[i] = res[4]
    if periodic:  # g[n-1] = g[0] + L: the last node moves with the first
        grad[0] += grad[n - 1]
        diag[0] += diag[n - 1]
    return F


@_jit
def _solve_tridiagonal(lower, diag, upper, rhs, x, cp, dq):  # pragma: no cover
    """Thomas algorithm (no pivoting: the caller checks that the answer is finite and useful)."""
    N = diag.shape[0]
    cp[0] = upper[0] / diag[0]
    dq[0] = rhs[0] / diag[0]
    for i in range(1, N):
        den = diag[i] - lower[i] * cp[i - 1]
        cp[i] = upper[i] / den if i < N - 1 else 0.0
        dq[i] = (rhs[i] - lower[i] * dq[i - 1]) / den
    x[N - 1] = dq[N - 1]
    for i in range(N - 2, -1, -1):
        x[i] = dq[i] - cp[i] * x[i + 1]


@_jit
def _refine_kernel(q1, q2, gamma, periodic, max_iter, min_step, values, cross):  # pragma: no cover
    """Levenberg-Marquardt ascent of <q1, (q2, gamma)> over the warp, from the DP path.

    ``gamma`` (B, n): q2 positions (index units) at the n samples of q1, refined in place
    (every interval keeps a length >= 1e-3 sample); ``values`` (B,) receives the final
    inner products and ``cross`` (B, 3, 3) ``int q1 (q2, gamma)^T`` for the final warp.
    Open: the ends stay at 0 and m - 1.  Periodic: the seed gamma[0] moves too, with
    gamma[n-1] = gamma[0] + m - 1 (a cyclic tridiagonal system, solved by
    Sherman-Morrison).  Only steps that increase the value are taken.
    """
    B, n, _ = q1.shape
    m = q2.shape[1]
    L = m - 1.0
    scale = 1.0 / np.sqrt((n - 1.0) * (m - 1.0))
    C0 = np.zeros((m, 3))
    C1 = np.zeros((m, 3))
    pts = np.empty((n, 4, 3))
    res = np.empty(6)
    grad = np.empty(n)
    diag = np.empty(n)
    off = np.empty(n)
    sg = np.empty(n)
    sd = np.empty(n)
    so = np.empty(n)
    g_new = np.empty(n)
    lower = np.zeros(n)
    mdiag = np.zeros(n)
    upper = np.zeros(n)
    rhs = np.zeros(n)
    x = np.zeros(n)
    z = np.zeros(n)
    u_ = np.zeros(n)
    cp = np.zeros(n)
    dq = np.zeros(n)
    first = 0 if periodic else 1
    N = (n - 1) if periodic else (n - 2)
    dmin = min_step
    for b in range(B):
        Q = q2[b]
        for r in range(m - 1):
            for u in range(3):
                d = Q[r + 1, u] - Q[r, u]
                C0[r + 1, u] = C0[r, u] + Q[r, u] + 0.5 * d
                C1[r + 1, u] = C1[r, u] + r * Q[r, u] + 0.5 * r * d + 0.5 * Q[r, u] + d / 3.0
        g = gamma[b]
        F = _warp_value(q1[b], Q, C0, C1, g, periodic, pts, res, grad, diag, off)
        mu = 0.0
        for i in range(first, first + N):
            mu = max(mu, abs(diag[i]))
        mu = 1e-3 * mu + 1e-12
        mu0 = mu
        for _ in range(max_iter if N >= 1 else 0):
            # (-H + mu I) x = grad on the unknowns first .. first + N - 1
            for k in range(N):
                i = first + k
                mdiag[k] = -diag[i] + mu
                rhs[k] = grad[i]
                upper[k] = -off[i] if k < N - 1 else 0.0
                lower[k] = -off[i - 1] if k > 0 else 0.0
            if periodic and N >= 3:  # the corners (N-1, 0), (0, N-1) hold -off[n-2]
                corner = -off[n - 2]
                pivot = -mdiag[0]
                mdiag[0] -= pivot
                mdiag[N - 1] -= corner * corner / pivot
                _solve_tridiagonal(lower[:N], mdiag[:N], upper[:N], rhs[:N], x[:N], cp[:N], dq[:N])
                u_[:N] = 0.0
                u_[0] = pivot
                u_[N - 1] = corner
                _solve_tridiagonal(lower[:N], mdiag[:N], upper[:N], u_[:N], z[:N], cp[:N], dq[:N])
                fac = (x[0] + corner * x[N - 1] / pivot) / (1.0 + z[0] + corner * z[N - 1] / pivot)
                for k in range(N):
                    x[k] -= fac * z[k]
            else:
                _solve_tridiagonal(lower[:N], mdiag[:N], upper[:N], rhs[:N], x[:N], cp[:N], dq[:N])
            ascent = 0.0
            finite = True
            for k in range(N):
                ascent += x[k] * rhs[k]
                if not np.isfinite(x[k]):
                    finite = False
            if not finite or not ascent > 0.0:
                mu *= 10.0
                if mu > 1e10 * mu0:
                    break
                continue
            # the step x, shortened so that every interval keeps a length >= dmin
            t = 1.0
            for i in range(n - 1):
                si = x[i - first] if first <= i < first + N else 0.0
                j = i + 1
                if periodic and j == n - 1:
                    sj = x[0]
                else:
                    sj = x[j - first] if first <= j < first + N else 0.0
                if sj - si < 0.0:
                    t = min(t, 0.95 * (g[j] - g[i] - dmin) / (si - sj))
            if not t > 0.0:
                break
            for i in range(n):
                g_new[i] = g[i]
            for k in range(N):
                g_new[first + k] = g[first + k] + t * x[k]
            if periodic:
                g_new[n - 1] = g_new[0] + L
            F_new = _warp_value(q1[b], Q, C0, C1, g_new, periodic, pts, res, sg, sd, so)
            if F_new > F:
                gain = F_new - F
                F = F_new
                for i in range(n):
                    g[i] = g_new[i]
                    grad[i] = sg[i]
                    diag[i] = sd[i]
                    off[i] = so[i]
                mu = max(mu / 3.0, mu0 * 1e-6)
                if gain <= 1e-13 * abs(F):
                    break
            else:
                mu *= 4.0
                if mu > 1e10 * mu0:
                    break
        values[b] = F * scale
        cross[b, :, :] = 0.0
        for i in range(n - 1):
            _q2_point(Q, C0, C1, g[i], periodic, pts[0])
            _q2_point(Q, C0, C1, g[i + 1], periodic, pts[1])
            D = g[i + 1] - g[i]
            r1 = scale / np.sqrt(D)
            r3 = r1 / D
            for u in range(3):
                for v in range(3):
                    A0 = pts[1, 2, v] - pts[0, 2, v]
                    A1 = pts[1, 3, v] - pts[0, 3, v] - g[i] * A0
                    cross[b, u, v] += q1[b, i, u] * A0 * r1 + (q1[b, i + 1, u] - q1[b, i, u]) * A1 * r3


def _refine(q1, q2, gamma, periodic: bool):
    """Refined inner products (B,), cross covariances (B, 3, 3) and warps (B, n) from the warps ``gamma``.

    See :func:`_refine_kernel`; ``gamma`` is not modified.
    """
    values = np.empty(q1.shape[0])
    cross = np.empty((q1.shape[0], 3, 3))
    gamma = np.array(gamma, dtype=np.float64)
    _refine_kernel(np.ascontiguousarray(q1), np.ascontiguousarray(q2), gamma, bool(periodic),
                   _REFINE_ITERATIONS, _MIN_STEP, values, cross)
    return values, cross, gamma


# ---------------------------------------------------------------------------
# rotations and the alignment loops

def _identity_cross(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """``int q1 q2^T`` (B, 3, 3) for gamma = id, exact for the piecewise-linear interpolants."""
    h = 1.0 / (q1.shape[1] - 1)
    a1, b1, a2, b2 = q1[:, :-1], q1[:, 1:], q2[:, :-1], q2[:, 1:]
    return h * (np.einsum("bti,btj->bij", a1, a2 + 0.5 * b2) + np.einsum("bti,btj->bij", b1, b2 + 0.5 * a2)) / 3.0


def _rotated(q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rows of q (B, T, 3) rotated by R (B, 3, 3): ``R q(t)``."""
    return q @ R.transpose(0, 2, 1)


def _gram(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return np.matmul(q1, q2.transpose(0, 2, 1))


def _inverse_warp(gamma: np.ndarray, T2: int) -> np.ndarray:
    """The inverse (B, T2) of piecewise-linear increasing warps ``gamma`` (B, T1), in index units."""
    rows = np.arange(gamma.shape[1], dtype=np.float64)
    j = np.arange(T2, dtype=np.float64)
    return np.stack([np.interp(j, g, rows) for g in gamma])


def _refine_both_ways(q1, q2, R, gamma, periodic, rotation):
    """Refine the warp from both ends, ``q2`` onto ``q1`` and ``q1`` onto ``q2``, and keep the better.

    Both are exact inner products of achievable alignments (``<q2, (q1, g)> = <(q2, g^-1), q1>``),
    but the refinement places its nodes on the samples of the first curve, so each
    direction can end in a different local optimum; taking the better of the two makes
    the distance symmetric.  With ``rotation``, the best rotation for the refined warp
    and the refinement alternate :data:`_REFINED_ROTATIONS` times.
    """
    out = np.full(q1.shape[0], -np.inf)
    reverse = _inverse_warp(gamma, q2.shape[1])
    for qa, qb, rot, g in ((q1, q2, R, gamma), (q2, q1, R.transpose(0, 2, 1), reverse)):
        values, cross, g = _refine(qa, _rotated(qb, rot), g, periodic)
        out = np.maximum(out, values)
        for _ in range(_REFINED_ROTATIONS if rotation else 0):
            rot = kabsch_rotation(cross @ rot)  # cross is taken with rot qb: cross @ rot is with qb
            values, cross, g = _refine(qa, _rotated(qb, rot), g, periodic)
            out = np.maximum(out, values)
    return out


def _align(q1, q2, opts: ElasticOptions, *, periodic=False):
    """Best inner products (B,) of SRVs on grids, q1 (B, T1, 3) and q2 (B, T2, 3).

    The DP (alternated with the best rotation when ``opts.rotation``), then the Newton
    refinement of the best warp both ways (when ``opts.refine``).  ``periodic``: closed
    curves whose grids repeat the seed at the end (the refinement also moves the
    seed).
    """
    B = q1.shape[0]
    if not opts.rotation:
        values, _, gamma = _solve_dp(_gram(q1, q2), q1, q2, opts.neighbourhood)
        if not opts.refine:
            return values
        identity = np.broadcast_to(np.eye(3), (B, 3, 3))
        return np.maximum(values, _refine_both_ways(q1, q2, identity, gamma, periodic, False))
    R = kabsch_rotation(_identity_cross(q1, q2))
    best = np.full(B, -np.inf)
    best_R = R
    best_gamma = np.zeros((B, q1.shape[1]))
    for _ in range(opts.rotation_iterations):
        values, cross, gamma = _solve_dp(_gram(q1, _rotated(q2, R)), q1, q2, opts.neighbourhood)
        R_next = kabsch_rotation(cross)
        for v, rot in ((values, R), (np.einsum("bij,bij->b", R_next, cross), R_next)):
            better = v > best
            best = np.where(better, v, best)
            best_R = np.where(better[:, None, None], rot, best_R)
            best_gamma = np.where(better[:, None], gamma, best_gamma)
        R = R_next
    if not opts.refine:
        return best
    return np.maximum(best, _refine_both_ways(q1, q2, best_R, best_gamma, periodic, True))


def _canonical_swap(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Per pair (B,), whether ``(q2, q1)`` comes before ``(q1, q2)``: at their first differing value."""
    a, b = q1.reshape(len(q1), -1), q2.reshape(len(q2), -1)
    first = np.argmax(a != b, axis=1)
    rows = np.arange(len(a))
    return a[rows, first] > b[rows, first]


def _closed_grid(q: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Closed SRVs (B, T, 3) started at sample ``shifts[b]``, the seed repeated at the end: (B, T+1, 3)."""
    T = q.shape[1]
    idx = (np.arange(T + 1)[None, :] + shifts[:, None]) % T
    return q[np.arange(q.shape[0])[:, None], idx]


def _align_closed(q1, q2, opts: ElasticOptions):
    """Best inner products (B,) of closed SRVs q1, q2 (B, T, 3), over the seed of q2 too.

    One DP per candidate seed: every ``seed_step``-th sample, then the two samples beside
    the best.  With ``opts.rotation``, each seed's DP uses the rotation best for
    gamma = id, and is scored after one more rotation update (free: the DP gives the
    cross covariance).  Then :func:`_align` at the best seed, whose refinement moves
    the seed continuously.
    """
    B, T, _ = q1.shape
    step = min(opts.seed_step if opts.seed_step is not None else max(1, T // 8), T)
    q1g = _closed_grid(q1, np.zeros(B, dtype=np.int64))

    def search(shifts):  # (B, S) seeds -> the DP score (B, S) of each
        S = shifts.shape[1]
        a = np.repeat(q1g, S, axis=0)
        b = _closed_grid(np.repeat(q2, S, axis=0), shifts.reshape(-1))
        if not opts.rotation:
            return _solve_dp(_gram(a, b), a, b, opts.neighbourhood)[0].reshape(B, S)
        R = kabsch_rotation(_identity_cross(a, b))
        values, cross, _ = _solve_dp(_gram(a, _rotated(b, R)), a, b, opts.neighbourhood)
        return np.maximum(values, np.einsum("bij,bij->b", kabsch_rotation(cross), cross)).reshape(B, S)

    rows = np.arange(B)
    if opts.seed_window is not None:  # the curves share a start: only the seeds near it
        near = np.unique(np.arange(-opts.seed_window, opts.seed_window + 1) % T)
        shifts = np.broadcast_to(near, (B, len(near)))
        scores = search(shifts)
    else:
        shifts = np.broadcast_to(np.arange(0, T, step), (B, len(range(0, T, step))))
        scores = search(shifts)
    if step > 1 and opts.seed_window is None:
        near = (shifts[rows, np.argmax(scores, axis=1)][:, None] + np.array([-1, 1])[None, :]) % T
        shifts = np.concatenate([shifts, near], axis=1)
        scores = np.concatenate([scores, search(near)], axis=1)
    seed = shifts[rows, np.argmax(scores, axis=1)]
    refined = _align(q1g, _closed_grid(q2, seed), opts, periodic=True)
    return np.maximum(scores.max(axis=1), refined)


def batch_distances(a: np.ndarray, b: np.ndarray, opts: ElasticOptions) -> np.ndarray:
    """Elastic distances (n,) between trusted, finite curve stacks (n, Ta, 3) and (n, Tb, 3).

    Pairs are processed in chunks of about :data:`_CHUNK_NODES` DP nodes, which bounds the
    memory (the Gram matrices of a chunk, one per candidate seed for closed curves) while
    keeping the batches large enough for the per-call overhead not to matter.
    """
    size = opts.grid if opts.grid is not None else max(a.shape[1], b.shape[1])
    step = opts.seed_step if opts.seed_step is not None else max(1, size // 8)
    if not opts.closed:
        seeds = 1
    elif opts.seed_window is not None:
        seeds = min(size, 2 * opts.seed_window + 1)
    else:
        seeds = len(range(0, size, min(step, size))) + 2
    chunk = max(1, _CHUNK_NODES // (seeds * (size + 1) ** 2))
    Q1, _ = _srv_batch(_resample(a, size, opts.closed), opts.closed)
    Q2, _ = _srv_batch(_resample(b, size, opts.closed), opts.closed)
    out = np.empty(a.shape[0])
    for lo in range(0, a.shape[0], chunk):
        q1, q2 = Q1[lo:lo + chunk], Q2[lo:lo + chunk]
        if opts.closed and opts.seed_window is not None:
            # a window of seeds around the shared start is the same searched either way (a
            # shift s of q2 against q1 is a shift -s of q1 against q2), so one way suffices;
            # each pair is put in a canonical order first, so that the refinement's local
            # optima cannot make d(a, b) differ from d(b, a)
            swap = _canonical_swap(q1, q2)[:, None, None]
            values = _align_closed(np.where(swap, q2, q1), np.where(swap, q1, q2), opts)
        elif opts.closed:  # both ways (the seed search runs over the samples of the second curve)
            values = np.maximum(_align_closed(q1, q2, opts), _align_closed(q2, q1, opts))
        else:
            values = _align(q1, q2, opts)
        out[lo:lo + chunk] = np.arccos(np.clip(values, -1.0, 1.0))
    return out


# ---------------------------------------------------------------------------
# public distances

def elastic_distances(curves_a, curves_b, *, closed: bool = False, rotation: bool = False, grid=None,
                      neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
                      rotation_iterations: int = DEFAULT_ROTATION_ITERATIONS, seed_step=None,
                      refine: bool = True, seed_window=None):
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
        Number of samples per curve for the DP (``grid x grid`` nodes): both stacks are
        linearly resampled in their parameter to ``grid`` points first.  By default
        ``max(Ta, Tb)`` (no resampling when the sample counts agree).  Time grows as
        ``grid**2``.
    neighbourhood : int, optional
        Largest DP step along either axis (slopes of gamma in ``[1/n, n]``).  4 is
        about 1.5 times as fast, with the same values on similar curves but a
        weaker global search on dissimilar ones.
    rotation_iterations : int, optional
        DP solves alternated with the best rotation, when ``rotation`` (the refinement
        is then alternated 3 more times with the rotation, which gains most).
    seed_step : int, optional
        Closed curves: the seed search tries every ``seed_step``-th sample (default
        ``T // 8``), then the two samples beside the best, both ways; the refinement
        then moves the seed continuously.  ``seed_step=1`` tries every sample (about 4
        times slower at T = 50); measured, the default is at most 0.013 rad above it on
        independent closed curves, 0.003 with rotation, and equal on similar ones.
    refine : bool, optional
        Refine the DP warp by Newton steps (both ways, see the module notes).  Without
        it, the plain DP on the grid, as fdasrsf's ``optimum_reparam_curve``.
    seed_window : int, optional
        Closed curves whose first samples already correspond (the 3PRL level curves,
        which start at the reference half-plane): the seed search tries only the
        ``2 * seed_window + 1`` samples around the first, instead of the whole curve
        (``seed_step`` is then not used); the refinement still moves the seed
        continuously.  ``seed_window=1`` costs 3 DPs instead of 2 x 11, ``seed_window=0`` one.

    Returns
    -------
    (n,) float64
        ``arccos`` of the best inner product, in radians, in ``[0, pi]``.

    Raises
    ------
    ValueError, TypeError
        Bad shapes, fewer than 4 samples, non-finite values, bad options.
    TprlError
        A curve of zero length (or whose finite-difference velocity vanishes everywhere).

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 30)[:, None]
    >>> c = np.hstack([t, t ** 2, 0 * t])
    >>> elastic_distances(np.stack([c, c]), np.stack([c, 3 * c + 1])).round(8).tolist()
    [0.0, 0.0]
    """
    opts = check_options(closed=closed, rotation=rotation, grid=grid, neighbourhood=neighbourhood,
                          rotation_iterations=rotation_iterations, seed_step=seed_step, refine=refine,
                          seed_window=seed_window)
    a = _check_curve_stack(curves_a, "curves_a", stack=True)
    b = _check_curve_stack(curves_b, "curves_b", stack=True)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"curves_a and curves_b must hold the same number of curves; "
                         f"got shapes {a.shape} and {b.shape}")
    _check_curve_values(a, "curves_a", opts.closed)
    _check_curve_values(b, "curves_b", opts.closed)
    if a.shape[0] == 0:
        return np.zeros(0)
    return batch_distances(a, b, opts)


def elastic_distance(c1, c2, *, closed: bool = False, rotation: bool = False, grid=None,
                     neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
                     rotation_iterations: int = DEFAULT_ROTATION_ITERATIONS, seed_step=None,
                     refine: bool = True, seed_window=None) -> float:
    """The elastic shape distance between two curves: ``arccos <q1, (q2, gamma*)>`` on the preshape sphere.

    ``q1, q2`` are the unit-norm SRV functions (:func:`srv`) and ``gamma*`` the best
    reparametrization of ``c2``, by dynamic programming and Newton refinement; with
    ``rotation``, also the best rotation; for ``closed`` curves, also the best starting
    point.  Invariant to translation and scale of either curve; see the module notes for
    the discretization.

    Parameters
    ----------
    c1, c2 : (T1, 3), (T2, 3) float64
        Open curves (radial curves, from the face centre outwards) or closed ones (level
        curves, without repeating the first sample); ``T >= 4``.
    closed, rotation, grid, neighbourhood, rotation_iterations, seed_step, refine, seed_window
        As in :func:`elastic_distances`.

    Returns
    -------
    float
        The distance in radians, in ``[0, pi]``.  Symmetric to rounding, except with
        ``rotation`` on open curves far apart: within 0.01 there.

    Raises
    ------
    ValueError, TypeError
        Bad shapes, fewer than 4 samples, non-finite values, bad options.
    TprlError
        A curve of zero length (or whose finite-difference velocity vanishes everywhere).

    Examples
    --------
    A quarter circle against a segment: with the best rotation and no warping, the
    distance would be ``arccos(sin(pi/4) / (pi/4)) = 0.451``; the warp gains a little.

    >>> s = np.linspace(0.0, np.pi / 2, 40)
    >>> arc = np.stack([np.cos(s), np.sin(s), 0 * s], axis=1)
    >>> line = np.stack([s, 0 * s, 0 * s], axis=1)
    >>> round(elastic_distance(arc, 10 * arc + 5), 8)
    0.0
    >>> round(elastic_distance(arc, line, rotation=True), 2)
    0.44
    """
    opts = check_options(closed=closed, rotation=rotation, grid=grid, neighbourhood=neighbourhood,
                          rotation_iterations=rotation_iterations, seed_step=seed_step, refine=refine,
                          seed_window=seed_window)
    a = _check_curve_stack(c1, "c1", stack=False)
    b = _check_curve_stack(c2, "c2", stack=False)
    _check_curve_values(a, "c1", opts.closed)
    _check_curve_values(b, "c2", opts.closed)
    return float(batch_distances(a[None], b[None], opts)[0])


@dataclass(frozen=True, eq=False)
class ElasticAlignment:
    """How two open curves match: :func:`elastic_alignment`'s result.

    Attributes
    ----------
    distance : float
        Radians, as :func:`elastic_distance` gives it (no rotation).
    t : (T,) float64
        The parameter of the first curve's samples, ``i / (T - 1)``.
    gamma : (T,) float64
        The parameter of the second curve matched to each: increasing, from 0 to 1.
    """

    distance: float
    t: np.ndarray
    gamma: np.ndarray

    def matched(self, c2) -> np.ndarray:
        """The points (T, 3) of ``c2`` (sampled on a uniform parameter) matched to the first curve's samples."""
        c2 = _check_curve_stack(c2, "c2", stack=False)
        u = np.linspace(0.0, 1.0, len(c2))
        return np.stack([np.interp(self.gamma, u, c2[:, k]) for k in range(3)], axis=1)


def elastic_alignment(c1, c2, *, grid=None, neighbourhood: int = DEFAULT_NEIGHBOURHOOD) -> ElasticAlignment:
    """The elastic distance between two open curves and the reparametrization ``gamma*`` of ``c2`` that reaches it.

    The same alignment as :func:`elastic_distance` (without rotation): the DP, then
    the Newton refinement both ways, the better kept; ``gamma`` is that warp, from
    the samples of ``c1`` to the parameter of ``c2``.  For drawing which point of one
    curve matches which of the other (``notebooks/04_curve_matchers.ipynb``).

    Parameters
    ----------
    c1, c2 : (T1, 3), (T2, 3) float64
        Open curves, ``T >= 4``.
    grid, neighbourhood
        As in :func:`elastic_distances`.

    Returns
    -------
    ElasticAlignment
        ``distance``, ``t`` and ``gamma`` of length ``grid`` (default ``max(T1, T2)``).

    Examples
    --------
    A curve against itself run at another speed, ``c2(u) = c1(u^2)``: a distance of
    nearly 0 (the discretization's), and ``gamma`` undoes the speed, ``gamma(t) = sqrt(t)``.

    >>> t = np.linspace(0.0, 1.0, 40)
    >>> arc = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    >>> fast = np.stack([np.cos(t ** 2), np.sin(t ** 2), 0 * t], axis=1)
    >>> a = elastic_alignment(arc, fast)
    >>> bool(a.distance < 0.02), bool(np.abs(a.gamma - np.sqrt(a.t)).max() < 0.005)
    (True, True)
    """
    opts = check_options(closed=False, rotation=False, grid=grid, neighbourhood=neighbourhood,
                         rotation_iterations=DEFAULT_ROTATION_ITERATIONS, seed_step=None, refine=True)
    a = _check_curve_stack(c1, "c1", stack=False)
    b = _check_curve_stack(c2, "c2", stack=False)
    _check_curve_values(a, "c1", False)
    _check_curve_values(b, "c2", False)
    size = opts.grid if opts.grid is not None else max(len(a), len(b))
    q1, _ = _srv_batch(_resample(a[None], size, False), False)
    q2, _ = _srv_batch(_resample(b[None], size, False), False)
    value, _, gamma = _solve_dp(_gram(q1, q2), q1, q2, opts.neighbourhood)
    forward, _, onto_q1 = _refine(q1, q2, gamma, False)
    backward, _, onto_q2 = _refine(q2, q1, _inverse_warp(gamma, size), False)
    candidates = [(value[0], gamma), (forward[0], onto_q1), (backward[0], _inverse_warp(onto_q2, size))]
    best, warp = max(candidates, key=lambda c: c[0])
    return ElasticAlignment(float(np.arccos(np.clip(best, -1.0, 1.0))), np.linspace(0.0, 1.0, size),
                            warp[0] / (size - 1.0))


def _combine(d: np.ndarray, combine: str, trim: float) -> float:
    """``d`` (n,) combined: mean, median, or mean of the ``n - floor(trim n)`` smallest (at least 1)."""
    if combine == "mean":
        return float(np.mean(d))
    if combine == "median":
        return float(np.median(d))
    keep = max(1, d.size - int(math.floor(trim * d.size)))
    return float(np.mean(np.sort(d)[:keep]))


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
                          rotation_iterations: int = DEFAULT_ROTATION_ITERATIONS, seed_step=None,
                          refine: bool = True, seed_window=None) -> float:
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
    closed, rotation, grid, neighbourhood, rotation_iterations, seed_step, refine, seed_window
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
    opts = check_options(closed=closed, rotation=rotation, grid=grid, neighbourhood=neighbourhood,
                          rotation_iterations=rotation_iterations, seed_step=seed_step, refine=refine,
                          seed_window=seed_window)
    if not isinstance(combine, str) or combine not in COMBINE_RULES:
        raise ValueError(f"combine must be one of {COMBINE_RULES}; got {combine!r}")
    if isinstance(trim, (bool, np.bool_)) or not isinstance(trim, (int, float, np.integer, np.floating)):
        raise TypeError(f"trim must be a number; got {type(trim).__name__} {trim!r}")
    if not 0.0 <= float(trim) < 1.0:
        raise ValueError(f"trim must be in [0, 1); got {trim}")
    a = _check_curve_stack(curves_a, "curves_a", stack=True)
    b = _check_curve_stack(curves_b, "curves_b", stack=True)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"curves_a and curves_b must hold the same number of curves; "
                         f"got shapes {a.shape} and {b.shape}")
    usable_a = _check_mask(mask_a, a.shape[0], "mask_a")
    usable_b = _check_mask(mask_b, b.shape[0], "mask_b")
    both = usable_a & usable_b
    if not both.any():
        raise TprlError(f"no curve is usable in both faces ({int(usable_a.sum())} and "
                        f"{int(usable_b.sum())} usable curves of {a.shape[0]}, none in common)")
    a, b = a[both], b[both]
    _check_curve_values(a, "curves_a (usable curves)", opts.closed)
    _check_curve_values(b, "curves_b (usable curves)", opts.closed)
    return _combine(batch_distances(a, b, opts), combine, float(trim))
