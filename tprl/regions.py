"""The region baseline: match only the parts of the face that expressions deform least.

Mian, Bennamoun and Owens (TPAMI 2007, "An efficient multimodal 2D-3D hybrid
approach to automatic face recognition") match two faces on two rigid regions
only, the *nose* and the *eyes-forehead*, leaving out the mouth, the cheeks
below the nose and the chin, which every expression moves.  This module cuts
those regions out of a face's vertices and compares two regions by ICP and the
Hausdorff distance, like the whole-surface baseline (``baseline_mesh_icp`` of
:mod:`tprl.study`, :func:`tprl.distances.hausdorff_icp`).

How a vertex is placed (:func:`rigid_region`)
---------------------------------------------
The region is measured in a *face frame* built from the three reference points
(right eye outer corner ``r``, left eye outer corner ``l``, nose tip ``n``) and
the vertices near the middle of the face:

* the *side* direction ``e`` is the eye line, from ``r`` to ``l``;
* the *frontal* direction ``f`` is, among the directions perpendicular to
  ``e``, the one of least variance of the vertices within
  :attr:`RegionConfig.pose_radius` of the face centre ``c = (n + m) / 2``
  (``m = (r + l) / 2``), turned so that the nose tip lies in front of the eye
  corners (the Hotelling transform Mian et al. use for pose correction,
  restricted to the upper face so that an open mouth does not tilt it);
* the *up* direction ``u`` is the part of ``m - n`` perpendicular to both.

The radial frame of a :class:`~tprl.descriptor.Descriptor` cannot serve
directly: its axis is the normal of the reference triangle, which the nose
tip tilts some 45 degrees from the frontal direction, so "above the eyes" along
its up direction would take in the cheeks at the sides of the face and leave
out the bridge of the nose.

With heights ``h = u . (p - n)`` (the eye corners at height ``h_e = u . (m - n)``)
and lateral offsets ``s = e . (p - m)``, a vertex ``p`` is in

* the nose region if ``|p - n| <= nose_radius`` and ``h >= -nose_base``;
* the eyes-forehead region if ``h_e - below_eyes <= h <= h_e + forehead_height``
  and ``|s| <= half_width * |l - r|``;

and the rigid region is their union.

Every quantity above is a distance or is built from differences of the input
points, so the mask is unchanged by any rigid motion applied to both the points
and the reference points: in particular it does not matter whether it is
computed on a scan or, as :func:`region_points` does, in the descriptor's
canonical frame (:func:`tprl.distances.canonical_points`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .distances import canonical_points, hausdorff_icp
from .errors import ConfigError, ConfigTypeError, TprlError
from .mesh import validate_points

__all__ = [
    "RegionConfig",
    "rigid_region",
    "region_points",
    "region_icp_distance",
]


@dataclass(frozen=True)
class RegionConfig:
    """Where the nose and eyes-forehead regions end (lengths in mm).

    Parameters
    ----------
    nose_radius : float
        The nose region is within this distance of the nose tip.  35 mm holds
        the external nose up to the lower two thirds of the dorsum, alae
        included (their outer edges lie some 30 mm from the tip), with the
        inner edge of the cheeks beside them.
    nose_base : float
        How far below the nose tip (along the up direction) the nose region
        stops.  The base of the nostrils lies 10 to 14 mm below the tip; the
        upper lip, which smiling and disgust lift, starts right under it.
    below_eyes : float
        How far below the outer eye corners the eyes-forehead region starts.
        10 mm keeps the lower eyelids (about 7 mm below the corners) and leaves
        out the upper cheeks that the cheek raiser (smiling) pushes up.
    forehead_height : float
        How far above the outer eye corners the eyes-forehead region goes.
        The brows lie 15 to 30 mm above the corners; 50 mm takes in the lower
        forehead and stops short of the hairline, near the 80 mm crop around the
        nose tip that Mian et al. use.
    half_width : float
        Half-width of the eyes-forehead band, in units of the distance between
        the outer eye corners (about 95 mm): 0.6 reaches some 10 mm beyond
        each outer corner, over the whole orbit and the edge of the temples.
    pose_radius : float
        Radius of the ball, centred midway between the nose tip and the midpoint
        of the eye corners, whose vertices give the frontal direction.  60 mm
        covers forehead, eyes, nose and upper cheeks, and leaves out the chin
        and jaw that an open mouth moves.
    min_points : int
        The fewest vertices each region may hold for :func:`region_points`.

    Raises
    ------
    ValueError
        If a length is not a finite number (positive, or non-negative for
        ``nose_base`` and ``below_eyes``), or ``min_points`` not an integer >= 3.

    Examples
    --------
    >>> RegionConfig().nose_radius
    35.0
    >>> RegionConfig(forehead_height=-5)
    Traceback (most recent call last):
    ...
    tprl.errors.ConfigError: forehead_height must be a finite positive number of mm, got -5
    """

    nose_radius: float = 35.0
    nose_base: float = 10.0
    below_eyes: float = 10.0
    forehead_height: float = 50.0
    half_width: float = 0.6
    pose_radius: float = 60.0
    min_points: int = 50

    def __post_init__(self):
        for name in ("nose_radius", "forehead_height", "half_width", "pose_radius",
                     "nose_base", "below_eyes"):
            value = getattr(self, name)
            zero_ok = name in ("nose_base", "below_eyes")
            unit = "" if name == "half_width" else " of mm"
            kind = "non-negative" if zero_ok else "positive"
            if (isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating))
                    or not math.isfinite(value) or value < 0 or (value == 0 and not zero_ok)):
                raise ConfigError(f"{name} must be a finite {kind} number{unit}, got {value!r}")
            object.__setattr__(self, name, float(value))
        m = self.min_points
        if isinstance(m, (bool, np.bool_)) or not isinstance(m, (int, np.integer)) or m < 3:
            raise ConfigError(f"min_points must be an integer of at least 3 (ICP needs 3 points), got {m!r}")
        object.__setattr__(self, "min_points", int(m))


def _check_config(config) -> RegionConfig:
    if config is None:
        return RegionConfig()
    if not isinstance(config, RegionConfig):
        raise ConfigTypeError(f"config must be a RegionConfig, got {type(config).__name__}")
    return config


def _check_reference_points(reference_points) -> np.ndarray:
    R = np.asarray(reference_points, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"reference_points must have shape (3, 3) (right eye, left eye, nose tip), got {R.shape}")
    if not np.isfinite(R).all():
        raise ValueError("reference_points holds NaN or infinite coordinates")
    if np.linalg.norm(R[1] - R[0]) == 0:
        raise ValueError("reference_points: the two eye corners coincide")
    return R


def _face_axes(P, R, config: RegionConfig):
    """The side, frontal and up unit vectors of the face (see the module's docstring)."""
    right, left, tip = R
    mid = (right + left) / 2
    e = (left - right) / np.linalg.norm(left - right)
    centre = (tip + mid) / 2
    near = P[np.sum((P - centre) ** 2, axis=1) <= config.pose_radius ** 2]
    if len(near) < 3:
        raise TprlError(f"only {len(near)} vertices lie within {config.pose_radius:g} mm of the face centre "
                        "(between the nose tip and the eyes): too few to find the frontal direction; "
                        "is the face cropped above the eyes?")
    # An orthonormal basis (a, b) of the plane perpendicular to the eye line, and the
    # least-variance direction of the nearby vertices in that plane.
    a = np.cross(e, np.eye(3)[int(np.argmin(np.abs(e)))])
    a /= np.linalg.norm(a)
    b = np.cross(e, a)
    Q = (near - near.mean(axis=0)) @ np.stack([a, b]).T
    _, vectors = np.linalg.eigh(Q.T @ Q)
    f = vectors[0, 0] * a + vectors[1, 0] * b
    if f @ (tip - mid) < 0:
        f = -f
    up = (mid - tip) - ((mid - tip) @ e) * e - ((mid - tip) @ f) * f
    norm = np.linalg.norm(up)
    if norm == 0:
        raise TprlError("the nose tip lies straight in front of the eye line: no up direction")
    return e, f, up / norm


def _region_parts(P, R, config: RegionConfig):
    """The nose mask and the eyes-forehead mask, (n,) bool each."""
    right, left, tip = R
    mid = (right + left) / 2
    e, _, up = _face_axes(P, R, config)
    height = (P - tip) @ up
    eye_height = (mid - tip) @ up
    nose = (np.sum((P - tip) ** 2, axis=1) <= config.nose_radius ** 2) & (height >= -config.nose_base)
    band = config.half_width * np.linalg.norm(left - right)
    eyes_forehead = ((height >= eye_height - config.below_eyes) & (height <= eye_height + config.forehead_height)
                     & (np.abs((P - mid) @ e) <= band))
    return nose, eyes_forehead


def rigid_region(points, reference_points, *, config: RegionConfig | None = None) -> np.ndarray:
    """Which points lie in the nose or eyes-forehead region (Mian et al. 2007).

    Parameters
    ----------
    points : (n, 3) float64
        A face's vertices, e.g. in its canonical frame
        (:func:`tprl.distances.canonical_points`).
    reference_points : (3, 3) float64
        Right eye outer corner, left eye outer corner and nose tip, in the same
        frame as ``points``.
    config : RegionConfig, optional
        Where the regions end; the defaults if omitted.

    Returns
    -------
    mask : (n,) bool
        True for the points of the nose region or of the eyes-forehead region
        (see the module's docstring).  The mask is invariant to a rigid motion
        applied to both ``points`` and ``reference_points``, so it is the same
        on a scan and in its canonical frame.

    Raises
    ------
    ValueError
        If an array has the wrong shape or non-finite values, or the eye
        corners coincide.
    TypeError
        If ``config`` is not a RegionConfig.
    TprlError
        If fewer than 3 points lie within ``config.pose_radius`` of the face
        centre, so that the frontal direction cannot be found.

    Examples
    --------
    A flat face in the plane z = 0 (x across, y up), nose tip at the origin,
    eye corners 48 mm above it:

    >>> x, y = np.meshgrid(np.arange(-70.0, 71, 10), np.arange(-80.0, 111, 10))
    >>> P = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    >>> R = np.array([[-48.0, 48, 0], [48, 48, 0], [0, 0, 0]])
    >>> mask = rigid_region(P, R)
    >>> def inside(x, y):
    ...     return bool(mask[np.flatnonzero((P[:, 0] == x) & (P[:, 1] == y))[0]])
    >>> inside(0, 0), inside(-50, 50), inside(0, 90), inside(0, -30), inside(40, 0)
    (True, True, True, False, False)
    """
    P = validate_points(points, name="points")
    R = _check_reference_points(reference_points)
    nose, eyes_forehead = _region_parts(P, R, _check_config(config))
    return nose | eyes_forehead


def region_points(V, descriptor, *, config: RegionConfig | None = None) -> np.ndarray:
    """The rigid region of a face's vertices, in the descriptor's canonical frame.

    Parameters
    ----------
    V : (n, 3) float64
        The vertices of the mesh the descriptor describes.
    descriptor : Descriptor
        Gives C_e, the radial frame and the reference points.
    config : RegionConfig, optional
        Where the regions end; the defaults if omitted.

    Returns
    -------
    (m, 3) float64
        ``canonical_points(V[mask], descriptor.center, descriptor.frame)`` with
        ``mask`` from :func:`rigid_region`: ready for :func:`region_icp_distance`.

    Raises
    ------
    TprlError
        If the nose region or the eyes-forehead region holds fewer than
        ``config.min_points`` vertices (the face is cropped, or the reference
        points are not on it), or the frontal direction cannot be found.

    Examples
    --------
    >>> import tprl
    >>> from tprl.data.synthetic import synthetic_face
    >>> mesh = synthetic_face().mesh
    >>> P = region_points(mesh.V, tprl.describe(mesh))
    >>> P.shape[1], 0.2 < len(P) / mesh.n_vertices < 0.5
    (3, True)
    """
    if not all(hasattr(descriptor, name) for name in ("center", "frame", "reference_points")):
        raise TypeError(f"descriptor must be a Descriptor, got {type(descriptor).__name__}")
    config = _check_config(config)
    P = canonical_points(validate_points(V, name="V"), descriptor.center, descriptor.frame)
    R = _check_reference_points(canonical_points(descriptor.reference_points, descriptor.center, descriptor.frame))
    nose, eyes_forehead = _region_parts(P, R, config)
    for name, part, hint in (("nose", nose, "above the eyes"), ("eyes-forehead", eyes_forehead, "below the eyes")):
        count = int(part.sum())
        if count < config.min_points:
            raise TprlError(f"the {name} region holds only {count} vertices (at least {config.min_points} "
                            f"needed): is the face cropped {hint}, or are the reference points off the mesh?")
    return np.ascontiguousarray(P[nose | eyes_forehead])


def region_icp_distance(A, B, *, icp_points: int | None = 2000) -> float:
    """ICP + Hausdorff distance between two rigid regions, in mm.

    The whole-surface baseline's measure (:func:`tprl.distances.hausdorff_icp`)
    on the regions alone.  A top-level function, so that it and
    ``functools.partial(region_icp_distance, icp_points=...)`` pickle for
    parallel workers.

    Parameters
    ----------
    A : (n, 3) float64
    B : (m, 3) float64
        Regions from :func:`region_points`, each in its face's canonical frame
        (so roughly aligned already).
    icp_points : int or None
        ICP runs on an evenly strided subset of at most this many points of
        each region (None: all of them); the Hausdorff distance uses every point.

    Returns
    -------
    float
        The symmetric Hausdorff distance after aligning ``A`` onto ``B``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> A = rng.uniform(-50, 50, size=(500, 3))
    >>> round(region_icp_distance(A, A + [0.5, 0.0, 0.0]), 6)
    0.0
    """
    A = validate_points(A, name="A")
    B = validate_points(B, name="B")
    if len(A) < 3 or len(B) < 3:
        raise ValueError(f"regions need at least 3 points each for ICP, got {len(A)} and {len(B)}")
    if icp_points is not None and (isinstance(icp_points, (bool, np.bool_))
                                   or not isinstance(icp_points, (int, np.integer)) or icp_points < 3):
        raise ValueError(f"icp_points must be None or an integer of at least 3, got {icp_points!r}")
    return hausdorff_icp(A, B, icp_points=None if icp_points is None else int(icp_points))
