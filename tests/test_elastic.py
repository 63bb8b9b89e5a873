"""Elastic (SRV) shape distances: invariances, reparametrizations, fdasrsf, closed curves, faces."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import tprl.elastic as elastic
from tprl.elastic import elastic_alignment, elastic_distance, elastic_distances, face_elastic_distance, srv
from tprl.errors import TprlError


# ---------------------------------------------------------------------------
# curves

def _open_curve(rng, T=50, modes=3, trend=2.0):
    """A random smooth open curve: low Fourier modes plus a drift, sampled on t = linspace(0, 1, T)."""
    t = np.linspace(0.0, 1.0, T)[:, None]
    c = t * rng.normal(size=3) * trend
    for f in range(1, modes + 1):
        c = c + np.cos(np.pi * f * t) * rng.normal(size=3) / f + np.sin(np.pi * f * t) * rng.normal(size=3) / f
    return c


def _closed_curve(rng, T=50):
    th = 2 * np.pi * np.arange(T)[:, None] / T
    return sum(np.cos(f * th) * rng.normal(size=3) / f ** 1.5 + np.sin(f * th) * rng.normal(size=3) / f ** 1.5
               for f in (1, 2, 3))


def _warp(c, gamma):
    """c(gamma(t)) resampled on the same grid (linear interpolation of the samples)."""
    t = np.linspace(0.0, 1.0, len(c))
    return np.stack([np.interp(gamma(t), t, c[:, d]) for d in range(3)], axis=1)


def _exp_warp(a):
    return lambda t: np.expm1(a * t) / np.expm1(a)


def _similar(rng, c):
    """A perturbed, reparametrized copy of c: the kind of pair two faces' radial curves make."""
    return _warp(c + 0.15 * _open_curve(rng, len(c), trend=0.0), _exp_warp(rng.uniform(-0.9, 0.9)))


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _rotation_about_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _circle(T=64, start=0.0, a=1.0):
    """An ellipse with semi-axes (a, 1) sampled at T uniform angles from ``start`` (in samples)."""
    th = 2 * np.pi * (np.arange(T) + start) / T
    return np.stack([a * np.cos(th), np.sin(th), 0 * th], axis=1)


# ---------------------------------------------------------------------------
# SRV

def test_srv_of_a_segment_is_constant_and_has_unit_norm():
    t = np.linspace(0.0, 1.0, 11)
    q, length = srv(np.stack([0 * t, 3 * t, 4 * t], axis=1) + 7.0)
    assert length == pytest.approx(5.0)
    np.testing.assert_allclose(q, np.tile([0.0, 0.6, 0.8], (11, 1)), atol=1e-12)


def test_srv_is_exactly_unit_norm_and_invariant_to_scale_and_translation(rng):
    c = _open_curve(rng)
    q, length = srv(c)
    a, b = q[:-1], q[1:]
    norm2 = np.sum(a * a + a * b + b * b) / 3 / (len(q) - 1)  # the PL interpolant's L2 norm
    assert norm2 == pytest.approx(1.0, abs=1e-12)
    q3, length3 = srv(3 * c + [1.0, -2.0, 5.0])
    np.testing.assert_allclose(q3, q, atol=1e-12)
    assert length3 == pytest.approx(3 * length)


def test_srv_is_proportional_to_fdasrsf_curve_to_q(rng):
    cf = pytest.importorskip("fdasrsf.curve_functions", reason="fdasrsf is not installed (pip install fdasrsf)")
    c = _open_curve(rng)
    q_ours, _ = srv(c)
    q_fd = cf.curve_to_q(c.T.copy())[0].T  # fdasrsf is (n, T); its norm is sum / T, ours the PL norm
    ratio = np.sum(q_ours * q_fd) / np.sum(q_fd * q_fd)
    np.testing.assert_allclose(q_ours, ratio * q_fd, atol=1e-12)


# ---------------------------------------------------------------------------
# open curves: invariances

@pytest.mark.parametrize("rotation", [False, True])
def test_distance_of_a_curve_to_itself_is_zero(rng, rotation):
    for _ in range(3):
        c = _open_curve(rng)
        assert elastic_distance(c, c, rotation=rotation) < 1e-6


@pytest.mark.parametrize("T", [50, 100])
@pytest.mark.parametrize("gamma", [_exp_warp(0.6), _exp_warp(-1.2), lambda t: t + 0.1 * np.sin(2 * np.pi * t)],
                         ids=["exp0.6", "exp-1.2", "sine"])
def test_a_reparametrization_is_at_a_small_distance(T, gamma):
    t = np.linspace(0.0, 1.0, T)
    f = lambda s: np.stack([s, np.sin(3 * s), s ** 2 + 0.3 * np.cos(5 * s)], axis=1)  # noqa: E731
    c, cg = f(t), f(gamma(t))  # the same curve, parametrized by t and by gamma(t)
    q1, _ = srv(c)
    q2, _ = srv(cg)
    unwarped = np.arccos(np.sum(q1[:-1] * (2 * q2[:-1] + q2[1:]) + q1[1:] * (2 * q2[1:] + q2[:-1])) / 6 / (T - 1))
    d = elastic_distance(c, cg)
    # what is left is the SRVs' own discretization error, halved when T doubles
    # (measured 2e-3 to 7.6e-3 at T = 50, 0.9e-3 to 3.7e-3 at T = 100), against 0.23-0.45 unwarped
    assert d < 0.01
    assert d < unwarped / 10
    # the DP alone is limited by its finite set of slopes, not by T (measured 0.024-0.038)
    assert elastic_distance(c, cg, refine=False) < 0.05
    # resampling c(gamma(t)) from the samples of c only adds O(1/T^2)
    assert elastic_distance(c, _warp(c, gamma)) < 0.01


@pytest.mark.parametrize("gamma", [_exp_warp(0.6), _exp_warp(-1.2)], ids=["exp0.6", "exp-1.2"])
def test_the_alignment_finds_the_reparametrization(gamma):
    t = np.linspace(0.0, 1.0, 60)
    f = lambda s: np.stack([s, np.sin(3 * s), s ** 2 + 0.3 * np.cos(5 * s)], axis=1)  # noqa: E731
    c, cg = f(t), f(gamma(t))  # c(t) = cg(gamma^-1(t)): the warp found is gamma's inverse
    a = elastic_alignment(c, cg)
    inverse = np.interp(t, gamma(t), t)
    assert np.abs(a.gamma - inverse).max() < 0.02
    assert a.gamma[0] == 0.0 and a.gamma[-1] == 1.0 and np.all(np.diff(a.gamma) > 0)
    np.testing.assert_allclose(a.matched(cg), c, atol=0.02)
    np.testing.assert_array_equal(a.t, t)


def test_the_alignment_reaches_the_distance(rng):
    for _ in range(5):
        c1 = _open_curve(rng, 50)
        c2 = _similar(rng, c1)
        a = elastic_alignment(c1, c2)
        assert a.distance == pytest.approx(elastic_distance(c1, c2), abs=1e-12)
        assert a.distance == pytest.approx(elastic_distance(c2, c1), abs=1e-12)
    with pytest.raises(ValueError, match=r"c2 must have shape \(T, 3\)"):
        elastic_alignment(c1, c2[None])


def test_distance_is_symmetric(rng):
    # open curves without rotation: the DP value is symmetric by construction, and the
    # refinement runs both ways and keeps the better, so only rounding (and ties) remain
    for _ in range(6):
        a = _open_curve(rng)
        for b, far in ((_open_curve(rng), True), (_similar(rng, a), False)):
            assert elastic_distance(a, b) == pytest.approx(elastic_distance(b, a), abs=1e-9)
            # with rotation, the refinement's local optima on curves far apart: within 0.01
            # (measured 8e-3 on 200 independent pairs, to rounding on similar ones)
            assert elastic_distance(a, b, rotation=True) == pytest.approx(
                elastic_distance(b, a, rotation=True), abs=0.01 if far else 1e-9)


def test_scale_and_translation_invariance(rng):
    a = _open_curve(rng)
    assert elastic_distance(a, 3 * a) < 1e-6
    move = lambda c: 0.5 * c + [1.0, 2.0, 3.0]  # noqa: E731
    b = _similar(rng, a)
    assert elastic_distance(a, b) == pytest.approx(elastic_distance(3 * a - 2.0, move(b)), abs=1e-9)
    # on curves far apart, the refinement is sensitive to rounding-level changes of the
    # input (many local optima): measured <= 4e-7 rad on 400 random pairs
    b = _open_curve(rng)
    assert elastic_distance(a, b) == pytest.approx(elastic_distance(3 * a - 2.0, move(b)), abs=1e-6)


def test_rotation_invariance_with_rotation_only(rng):
    R = _rotation_about_z(np.radians(60)) @ _rotation(rng)
    for _ in range(3):
        a = _open_curve(rng)
        b = _similar(rng, a)
        assert elastic_distance(a, a @ R.T, rotation=True) < 1e-6
        d = elastic_distance(a, b, rotation=True)
        # the whole alternation is rotation-equivariant: the same value to rounding
        assert elastic_distance(a, b @ R.T, rotation=True) == pytest.approx(d, abs=1e-6)
        assert elastic_distance(a, a @ R.T) > 0.3
        assert elastic_distance(a, b @ R.T) > d + 0.2


def test_different_sample_counts_and_grid(rng):
    t = np.linspace(0.0, 1.0, 400)
    c = np.stack([t, np.sin(3 * t), t ** 2], axis=1)
    assert elastic_distance(c[::8], c[::5]) < 0.01  # 50 and 80 samples of the same curve
    assert elastic_distance(c, c, grid=20) < 1e-6
    b = _warp(c, _exp_warp(0.8))
    assert elastic_distance(c, b, grid=60) == pytest.approx(elastic_distance(c[::1], b, grid=60))
    assert elastic_distance(c[::8], b[::8]) == pytest.approx(elastic_distance(c, b, grid=50), abs=0.01)


def test_batch_equals_one_pair_at_a_time(rng):
    A = np.stack([_open_curve(rng) for _ in range(5)])
    B = np.stack([_similar(rng, a) for a in A])
    for kw in ({}, {"rotation": True}):
        d = elastic_distances(A, B, **kw)
        np.testing.assert_allclose(d, [elastic_distance(a, b, **kw) for a, b in zip(A, B)], atol=1e-12)
    assert elastic_distances(A[:0], B[:0]).shape == (0,)


# ---------------------------------------------------------------------------
# agreement with fdasrsf

@pytest.fixture(scope="module")
def fdasrsf_curves():
    return pytest.importorskip("fdasrsf.curve_functions", reason="fdasrsf is not installed (pip install fdasrsf)")


def _fdasrsf_distance(cf, c1, c2):
    """fdasrsf's elastic shape distance: arccos <q1, q2*> of unit-norm SRVFs, gamma by its DP (no rotation)."""
    d, _ = cf.elastic_distance_curve(c1.T.copy(), c2.T.copy(), closed=0, rotation=False, scale=False)
    return d


def test_plain_dp_agrees_with_fdasrsf_on_random_curves(fdasrsf_curves):
    # the same algorithm: the DP on the T x T grid with slopes up to 7, as fdasrsf's.  The
    # two differ in discretization: exact integrals here; there, 3x resampled costs and a
    # distance evaluated after resampling c2(gamma) at the T samples, which smooths what
    # gamma compresses (so fdasrsf's values are mostly the larger ones).  Measured on 90
    # pairs at about 1.2 rad: 1.6% apart on average, from -6.5% to +3%.
    rng = np.random.default_rng(5)
    pairs = [(_open_curve(rng), _open_curve(rng)) for _ in range(12)]
    ours = elastic_distances(np.stack([a for a, _ in pairs]), np.stack([b for _, b in pairs]),
                             neighbourhood=7, refine=False)
    theirs = np.array([_fdasrsf_distance(fdasrsf_curves, a, b) for a, b in pairs])
    relative = ours / theirs - 1
    assert np.mean(np.abs(relative)) < 0.03
    assert np.all(np.abs(relative) < 0.08)


def test_default_distance_agrees_with_fdasrsf(fdasrsf_curves):
    rng = np.random.default_rng(6)
    # similar curves (a perturbed, reparametrized copy), distances 0.05-0.3 rad: within
    # 0.02 rad (measured at most 0.016, ours the smaller by 0.005 on average)
    A = [_open_curve(rng) for _ in range(12)]
    B = [_similar(rng, a) for a in A]
    ours = elastic_distances(np.stack(A), np.stack(B))
    theirs = np.array([_fdasrsf_distance(fdasrsf_curves, a, b) for a, b in zip(A, B)])
    np.testing.assert_allclose(ours, theirs, atol=0.02)
    # independent curves (about 1.2 rad): the refinement finds alignments fdasrsf's DP
    # misses; measured on 90 pairs: 2.6% smaller on average, from -9.6% to +2.4%
    A = [_open_curve(rng) for _ in range(12)]
    B = [_open_curve(rng) for _ in range(12)]
    ours = elastic_distances(np.stack(A), np.stack(B))
    theirs = np.array([_fdasrsf_distance(fdasrsf_curves, a, b) for a, b in zip(A, B)])
    relative = ours / theirs - 1
    assert -0.05 < np.mean(relative) < 0.0
    assert np.all((-0.12 < relative) & (relative < 0.04))


# ---------------------------------------------------------------------------
# closed curves

def test_circle_started_elsewhere_is_at_distance_zero():
    c = _circle()
    for shift in (1, 10, 37):
        assert elastic_distance(c, np.roll(c, shift, axis=0), closed=True) < 1e-9
    # between two samples: the refinement moves the seed continuously (without it the
    # cost would be 2 pi delta / T = 0.049 for delta = 1/2, T = 64)
    for start in (0.25, 0.5, 3.7):
        assert elastic_distance(c, _circle(start=start), closed=True) < 5e-3
    assert elastic_distance(c, _circle(start=0.5), closed=True, refine=False) == pytest.approx(np.pi / 64, rel=0.05)


def test_circle_to_ellipse_grows_with_eccentricity():
    c = _circle()
    d = [elastic_distance(c, np.roll(_circle(a=a), 9, axis=0), closed=True) for a in (1.1, 1.5, 2.0, 3.0)]
    assert d[0] > 0.01
    assert np.all(np.diff(d) > 0.05)
    # scale, translation and starting point do not matter; rotation does, unless allowed
    e = _circle(a=2.0)
    assert elastic_distance(c, 5 * np.roll(e, 20, axis=0) + 1.0, closed=True) == pytest.approx(d[2], abs=1e-6)
    R = _rotation(np.random.default_rng(0))
    assert elastic_distance(e, e @ R.T, closed=True, rotation=True) < 1e-6


def test_closed_distance_is_symmetric(rng):
    # the seed search runs both ways and keeps the better: symmetric by construction
    for _ in range(4):
        a, b = _closed_curve(rng), _closed_curve(rng)
        for rotation in (False, True):
            assert elastic_distance(a, b, closed=True, rotation=rotation) == pytest.approx(
                elastic_distance(b, a, closed=True, rotation=rotation), abs=1e-9)
        assert elastic_distance(a, np.roll(a, 13, axis=0), closed=True) < 1e-6
        R = _rotation(rng)
        assert elastic_distance(a, np.roll(a, 13, axis=0) @ R.T, closed=True, rotation=True) < 1e-6


def test_closed_reparametrization_is_at_a_small_distance():
    th = 2 * np.pi * np.arange(60) / 60
    f = lambda s: np.stack([np.cos(s) + 0.3 * np.cos(2 * s), np.sin(s), 0.2 * np.sin(3 * s)], axis=1)  # noqa: E731
    warped = th + 0.3 * np.sin(th) + 1.0  # another start, nonuniform speed
    assert elastic_distance(f(th), f(warped), closed=True) < 0.01


def test_a_seed_window_finds_a_shared_start_and_stays_symmetric(rng):
    th = 2 * np.pi * np.arange(60) / 60
    f = lambda s: np.stack([np.cos(s) + 0.3 * np.cos(2 * s), np.sin(s), 0.2 * np.sin(3 * s)], axis=1)  # noqa: E731
    # the same start (a warp that fixes 0, as two faces' level curves started at the reference half-plane)
    same_start = th + 0.3 * np.sin(th)
    for window in (0, 1):
        assert elastic_distance(f(th), f(same_start), closed=True, seed_window=window) < 0.01
    # a start 2 samples away: the window reaches it, and the refinement moves the seed the rest
    shifted = same_start + 2 * (2 * np.pi / 60)
    assert elastic_distance(f(th), f(shifted), closed=True, seed_window=2) < 0.01
    # the window trades the global search for speed: a far start is not found
    far = same_start + np.pi
    assert elastic_distance(f(th), f(far), closed=True, seed_window=1) > 10 * elastic_distance(
        f(th), f(far), closed=True)
    for _ in range(4):
        a, b = _closed_curve(rng), _closed_curve(rng)
        for window in (0, 2):
            assert elastic_distance(a, b, closed=True, seed_window=window) == pytest.approx(
                elastic_distance(b, a, closed=True, seed_window=window), abs=1e-9)
    with pytest.raises(ValueError, match="seed_window must be >= 0"):
        elastic_distance(f(th), f(th), closed=True, seed_window=-1)


# ---------------------------------------------------------------------------
# faces

def test_face_distance_combines_the_curves_both_faces_have(monkeypatch):
    # fake per-curve distances: curve i of face a is "at distance" a[i, 0, 0] = i / 10
    n = 10
    a = np.zeros((n, 5, 3))
    a[:, :, 0] = np.linspace(0.0, 1.0, 5)
    a[:, 0, 0] = np.arange(n) / 10
    b = a.copy()
    a[2] = np.nan  # unusable curves may hold NaN
    b[7] = np.nan
    mask_a = np.arange(n) != 2
    mask_b = np.arange(n) != 7
    seen = []

    def fake(x, y, opts):
        seen.append(x[:, 0, 0].copy())
        return x[:, 0, 0]

    monkeypatch.setattr(elastic, "batch_distances", fake)
    common = np.array([0, 1, 3, 4, 5, 6, 8, 9]) / 10
    assert face_elastic_distance(a, b, mask_a, mask_b) == pytest.approx(common.mean())
    np.testing.assert_allclose(seen[-1], common)
    assert face_elastic_distance(a, b, mask_a, mask_b, combine="median") == pytest.approx(0.45)
    # trim 0.25 of 8 distances: the 2 largest (0.8, 0.9) are dropped
    assert face_elastic_distance(a, b, mask_a, mask_b, combine="trimmed", trim=0.25) == pytest.approx(1.9 / 6)
    assert face_elastic_distance(a, b, mask_a, mask_b, combine="trimmed", trim=0.0) == pytest.approx(common.mean())
    assert face_elastic_distance(a, b, mask_a, mask_b, combine="trimmed", trim=0.99) == pytest.approx(0.0)


def test_face_distance_on_real_curves(rng):
    A = np.stack([_open_curve(rng) for _ in range(6)])
    B = np.stack([_similar(rng, c) for c in A])
    mask = np.array([True, True, False, True, True, True])
    B[2] = np.nan
    per_curve = elastic_distances(A[mask], B[mask])
    assert face_elastic_distance(A, B, mask_b=mask) == pytest.approx(per_curve.mean())
    assert face_elastic_distance(A, B, mask, mask, combine="median") == pytest.approx(np.median(per_curve))
    assert face_elastic_distance(A, A) == pytest.approx(0.0, abs=1e-6)
    R = _rotation(rng)
    assert face_elastic_distance(A, B @ R.T, mask_b=mask, rotation=True) == pytest.approx(
        face_elastic_distance(A, B, mask_b=mask, rotation=True), abs=1e-6)


def test_face_distance_needs_a_curve_in_common(rng):
    A = np.stack([_open_curve(rng) for _ in range(3)])
    with pytest.raises(TprlError, match="no curve is usable in both"):
        face_elastic_distance(A, A, np.array([True, False, False]), np.array([False, True, True]))


# ---------------------------------------------------------------------------
# bad input

def test_bad_curves_are_refused(rng):
    c = _open_curve(rng)
    with pytest.raises(ValueError, match=r"shape \(T, 3\); got shape \(50, 2\)"):
        elastic_distance(c[:, :2], c)
    with pytest.raises(ValueError, match=r"c2 must have shape"):
        elastic_distance(c, c.ravel())
    with pytest.raises(ValueError, match="at least 4 samples"):
        elastic_distance(c[:3], c)
    with pytest.raises(ValueError, match="at least 4 samples"):
        srv(c[:3])
    bad = c.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="c1 has NaN"):
        elastic_distance(bad, c)
    with pytest.raises(TypeError, match="array of numbers"):
        elastic_distance(c.astype(str), c)
    with pytest.raises(ValueError, match="without repeating the first sample"):
        elastic_distance(np.vstack([c, c[:1]]), c, closed=True)
    with pytest.raises(TprlError, match="zero length"):
        elastic_distance(np.ones((10, 3)), c)
    with pytest.raises(ValueError, match="same number of curves"):
        elastic_distances(np.stack([c, c]), c[None])
    with pytest.raises(ValueError, match=r"curves \[1\]"):
        elastic_distances(np.stack([c, bad]), np.stack([c, c]))


def test_bad_options_are_refused(rng):
    c = _open_curve(rng)
    faces = np.stack([c, c])
    with pytest.raises(ValueError, match="combine must be one of"):
        face_elastic_distance(faces, faces, combine="max")
    for trim in (1.0, -0.1):
        with pytest.raises(ValueError, match=r"trim must be in \[0, 1\)"):
            face_elastic_distance(faces, faces, combine="trimmed", trim=trim)
    with pytest.raises(TypeError, match="trim must be a number"):
        face_elastic_distance(faces, faces, trim="0.1")
    with pytest.raises(ValueError, match=r"mask_a must have shape \(2,\)"):
        face_elastic_distance(faces, faces, mask_a=np.array([True]))
    with pytest.raises(TypeError, match="mask_b must be a boolean array"):
        face_elastic_distance(faces, faces, mask_b=np.array([1, 0]))
    with pytest.raises(ValueError, match="usable curves"):
        face_elastic_distance(np.stack([c, np.full_like(c, np.nan)]), faces)
    with pytest.raises(ValueError, match="grid must be >= 4"):
        elastic_distance(c, c, grid=3)
    with pytest.raises(ValueError, match="neighbourhood must be >= 1"):
        elastic_distance(c, c, neighbourhood=0)
    with pytest.raises(TypeError, match="seed_step must be an int"):
        elastic_distance(c, c, seed_step=2.5)
    with pytest.raises(TypeError, match="closed must be a bool"):
        elastic_distance(c, c, closed="yes")


# ---------------------------------------------------------------------------
# the compiled kernels and their fallbacks give the same values

def test_numpy_dp_equals_the_compiled_kernel(rng):
    q1, _ = elastic._srv_batch(np.stack([_open_curve(rng, 30) for _ in range(4)]), False)
    q2, _ = elastic._srv_batch(np.stack([_open_curve(rng, 30) for _ in range(4)]), False)
    G = elastic._gram(q1, q2)
    compiled = elastic._solve_dp(G, q1, q2, 5, backend="compiled")
    fallback = elastic._solve_dp(G, q1, q2, 5, backend="numpy")
    for x, y in zip(compiled, fallback):
        np.testing.assert_allclose(x, y, atol=1e-12)


def test_without_numba_the_values_are_the_same():
    code = textwrap.dedent("""
        import sys
        sys.modules["numba"] = None  # import numba now fails
        import numpy as np
        import tprl.elastic as el
        assert not el._COMPILED
        t = np.linspace(0, 1, 16)[:, None]
        a = np.hstack([t, np.sin(3 * t), t ** 2])
        b = np.hstack([t ** 1.3, np.sin(3 * t ** 1.2), 0.1 * np.cos(4 * t)])
        th = 2 * np.pi * np.arange(12)[:, None] / 12
        c = np.hstack([np.cos(th), 1.2 * np.sin(th), 0.1 * np.cos(2 * th)])
        print(repr([el.elastic_distance(a, b), el.elastic_distance(a, b, rotation=True),
                    el.elastic_distance(c, np.roll(c * [1.3, 1, 1], 5, axis=0), closed=True)]))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    values = eval(out.stdout.strip().splitlines()[-1])  # noqa: S307 - our own subprocess's repr of floats
    t = np.linspace(0, 1, 16)[:, None]
    a = np.hstack([t, np.sin(3 * t), t ** 2])
    b = np.hstack([t ** 1.3, np.sin(3 * t ** 1.2), 0.1 * np.cos(4 * t)])
    th = 2 * np.pi * np.arange(12)[:, None] / 12
    c = np.hstack([np.cos(th), 1.2 * np.sin(th), 0.1 * np.cos(2 * th)])
    expected = [elastic_distance(a, b), elastic_distance(a, b, rotation=True),
                elastic_distance(c, np.roll(c * [1.3, 1, 1], 5, axis=0), closed=True)]
    np.testing.assert_allclose(values, expected, atol=1e-12)
