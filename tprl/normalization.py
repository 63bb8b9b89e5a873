"""Score normalization: distances that mean the same for every face, so that one threshold holds.

A distance matrix ``D`` (``(n_gallery, n_probes)``, smaller is more similar,
as in :mod:`tprl.evaluation`) compares faces whose distance scales differ: a
face with long curves or a strong expression lies farther from *everyone*.
Identification does not mind (each probe ranks the gallery on its own), but
verification applies one threshold to every pair.  Score normalization
rescales each distance by how far the faces involved lie from a *cohort*:
faces of a training population, never the test gallery's own other subjects
(unless the protocol says so and the report names it).

With ``G`` (``(n_gallery, n_cohort)``) the distances from each gallery face to
the cohort faces and ``P`` (``(n_probes, n_cohort)``) those from each probe,
and ``mu``, ``sigma`` the mean and the standard deviation (``ddof=1``) of a
row::

    z   (Z-norm, gallery side)   z[i, j] = (D[i, j] - mu(G[i])) / sigma(G[i])
    t   (T-norm, probe side)     t[i, j] = (D[i, j] - mu(P[j])) / sigma(P[j])
    s   (symmetric)              s[i, j] = (z[i, j] + t[i, j]) / 2
    as  (adaptive S-norm)        as ``s``, each row's statistics over its ``top_k``
                                 nearest cohort faces (the smallest distances)

A normalized distance is negative where the pair lies closer than the face's
typical impostor, so smaller still means more similar, and
:mod:`tprl.evaluation` measures it as it measures a distance.  Each method is
invariant to what it normalizes away: Z-norm to a per-gallery-face affine map
``a_i d + b_i`` (``a_i > 0``) of that face's distances (its column of ``D``
and its row of ``G`` alike), T-norm to a per-probe one; adaptive S-norm with
``top_k = n_cohort`` is S-norm.

References: Auckenthaler, Carey and Lloyd-Thomas, "Score normalization for
text-independent speaker verification systems", Digital Signal Processing
10, 2000 (Z- and T-norm); Matejka et al., "Analysis of score normalization in
multilingual speaker recognition", Interspeech 2017 (adaptive S-norm).
"""

from __future__ import annotations

import numbers

import numpy as np

from .config.normalization import SCORE_NORMS
from .errors import ConfigError, TprlError

__all__ = ["SCORE_NORMS", "cohort_statistics", "normalize_scores"]

#: The fewest cohort faces whose statistics mean anything.
MIN_COHORT = 2


def _distances(values, name: str, *, rows: int | None = None) -> np.ndarray:
    A = np.asarray(values, dtype=np.float64)
    if A.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix of distances, got shape {A.shape}")
    if rows is not None and A.shape[0] != rows:
        raise ValueError(f"{name} must have {rows} rows (one per face of D), got shape {A.shape}")
    bad = ~np.isfinite(A)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise TprlError(f"{name} holds {int(bad.sum())} non-finite distances; the first is {A[i, j]} at [{i}, {j}]")
    return A


def cohort_statistics(C, *, top_k: int | None = None, name: str = "cohort distances") -> tuple:
    """The mean and standard deviation (``ddof=1``) of each row of ``C``, over its ``top_k`` smallest values.

    Parameters
    ----------
    C : (n, n_cohort) array_like
        Distances from ``n`` faces to the cohort faces.
    top_k : int, optional
        Use only each row's ``top_k`` nearest cohort faces (every one by default).
    name : str
        What ``C`` is, for the messages.

    Returns
    -------
    mean, std : (n,) float64

    Raises
    ------
    TprlError
        If the cohort has fewer than :data:`MIN_COHORT` faces, or a face's
        distances to it do not vary (its standard deviation is 0: nothing to
        divide by).
    """
    C = _distances(C, name)
    k = C.shape[1] if top_k is None else _top_k(top_k)
    if min(k, C.shape[1]) < MIN_COHORT:
        raise TprlError(f"{name}: a cohort of {min(k, C.shape[1])} faces has no spread; give at least {MIN_COHORT}")
    if k < C.shape[1]:
        C = np.partition(C, k - 1, axis=1)[:, :k]
    mean = C.mean(axis=1)
    std = C.std(axis=1, ddof=1)
    flat = np.flatnonzero(~(std > 0))
    if flat.size:
        raise TprlError(f"{name}: face {int(flat[0])} lies at the same distance {mean[flat[0]]:.6g} from every "
                        f"cohort face it is compared with, so its distances cannot be normalized "
                        f"({flat.size} such faces)")
    return mean, std


def _top_k(value) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise ConfigError(f"top_k must be an int, got {type(value).__name__} {value!r}")
    if value < MIN_COHORT:
        raise ConfigError(f"top_k must be at least {MIN_COHORT}, got {value}")
    return int(value)


def normalize_scores(D, gallery_cohort=None, probe_cohort=None, method: str = "s", *,
                     top_k: int | None = None) -> np.ndarray:
    """``D`` normalized by the faces' distances to a cohort (see the module docstring for the formulas).

    Parameters
    ----------
    D : (n_gallery, n_probes) array_like
        The distances to normalize.
    gallery_cohort : (n_gallery, n_cohort) array_like
        Each gallery face's distances to the cohort (needed by ``z``, ``s``, ``as``).
    probe_cohort : (n_probes, n_cohort) array_like
        Each probe's distances to the cohort (needed by ``t``, ``s``, ``as``).
    method : {"none", "z", "t", "s", "as"}
    top_k : int, optional
        The cohort faces each face's statistics use with ``as`` (its nearest);
        required by ``as``, refused by the others.

    Returns
    -------
    (n_gallery, n_probes) float64
        The normalized distances (a new array; ``D`` itself with ``none``).

    Raises
    ------
    ConfigError
        On an unknown method, a missing cohort the method needs, or ``top_k``
        given to a method that does not use it.
    TprlError
        On non-finite distances, a cohort of fewer than two faces, or a face
        whose cohort distances do not vary.
    """
    if method not in SCORE_NORMS:
        raise ConfigError(f"score normalization must be one of {', '.join(SCORE_NORMS)}, got {method!r}")
    if (top_k is None) == (method == "as"):
        raise ConfigError("adaptive S-norm ('as') needs top_k, the cohort faces each face's statistics use"
                          if method == "as" else f"top_k is used by adaptive S-norm ('as') only, not {method!r}")
    D = _distances(D, "D")
    if method == "none":
        return D
    need_gallery, need_probe = method in ("z", "s", "as"), method in ("t", "s", "as")
    for needed, cohort, side in ((need_gallery, gallery_cohort, "gallery"), (need_probe, probe_cohort, "probe")):
        if needed and cohort is None:
            raise ConfigError(f"score normalization {method!r} needs the {side} faces' distances to a cohort "
                              f"({side}_cohort)")
    parts = []
    if need_gallery:
        G = _distances(gallery_cohort, "gallery_cohort", rows=D.shape[0])
        mean, std = cohort_statistics(G, top_k=top_k, name="gallery_cohort")
        parts.append((D - mean[:, None]) / std[:, None])
    if need_probe:
        P = _distances(probe_cohort, "probe_cohort", rows=D.shape[1])
        mean, std = cohort_statistics(P, top_k=top_k, name="probe_cohort")
        parts.append((D - mean[None, :]) / std[None, :])
    return parts[0] if len(parts) == 1 else 0.5 * (parts[0] + parts[1])
