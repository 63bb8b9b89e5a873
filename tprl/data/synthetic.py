"""The built-in synthetic face population: BU-3DFE's layout, no data files, deterministic by seed.

Every face is built procedurally, in millimetres, from a few dozen
anatomical parameters; nothing is read from disk.  A population of ``S``
subjects has BU-3DFE's 25 scans per subject (neutral, and anger, disgust,
fear, happiness, sadness, surprise at intensities 1-4), each generated on
demand from ``(seed, subject, expression, intensity)``, so the same call
always gives bit-identical meshes.

How a face is made
------------------
*Reference grid.*  A face is a height-field-like open surface over a
*reference domain*: coordinates ``(s, t)`` in mm, ``s`` across the face
(towards the subject's left, measured along the surface) and ``t`` up, with
the nose tip at ``(0, 0)``.  The domain's outline is smooth (a superellipse
above, an ellipse below: forehead to chin 180 mm, 184 mm across along the
surface, about 140 mm wide seen from the front).  It is covered by an
equilateral lattice of spacing ``resolution`` plus evenly spaced points on the
outline and the landmark points themselves, and triangulated once (Delaunay),
so every face of a population shares one topology: vertex ``i`` is the same
anatomical point on every face, as in a morphable model.

*Identity* (:class:`SyntheticSubject`).  A smooth warp of the domain moves
the features (eye spacing, nose length and width, mouth width, brow height,
chin height, forehead height); the warped domain is laid on a base surface
(an elliptic cross-section whose width and depth shrink towards the jaw, and a
midline profile); the anatomical features are added as smooth heights (nose
dorsum, tip and alae; eye sockets and eyeballs; brow ridges; cheekbones;
the maxillary "muzzle", lips and lip line; chin and mentolabial sulcus;
temples); and the whole face is scaled by its size, width, height and depth.
The means and spreads of the parameters are typical adult anthropometric
values (outer canthal width about 92 mm, nose tip 20-25 mm in front of the
cheeks, mouth width about 48 mm, face height about 180 mm, spreads of 3-5 %),
with a few sex differences; the average face was checked against the Surrey
Face Model's mean face (within a few mm almost everywhere), and the identity
and expression spreads against the SFM population (``experiments/face_statistics.py``).

*Expressions* are sums of FACS action units (:data:`ACTION_UNITS`: brow
raisers and lowerer, upper lid raiser, lid tightener, cheek raiser, nose
wrinkler, upper lip raiser, lip corner puller and depressor, lower lip
depressor, chin raiser, lip stretcher, lip pressor, jaw drop, jaw clencher),
each a smooth displacement field that acts where the muscle does: the jaw
drop, for instance, rotates the lower face about a hinge near the ear and
opens the mouth along the lip line into a cavity (the only place where the
surface is stretched hard: the band between the lips).  The six
prototypes use the usual FACS recipes (e.g. happiness = cheek raiser + lip
corner puller); each subject has their own gain for each unit, and level
``k`` is the full-intensity displacement times 0.25, 0.5, 0.75 or 1.0.

Landmarks and annotation
------------------------
Each scan's landmarks are exact vertex positions: ``right_eye_outer``,
``left_eye_outer``, ``right_eye_inner``, ``left_eye_inner`` and
``nose_tip``, the most prominent vertex of the nose along +z (the face's
frontal direction, before any pose).  :attr:`FaceScan.annotation` holds 83
points in BU-3DFE's order (:data:`ANNOTATION_GROUPS`), also vertices, moving
with the expression.

Coordinates are right-handed, in mm: x towards the subject's left (the
viewer's right), y up, z out of the face towards the viewer, so the subject's
right eye has x < 0; the unposed nose tip is near the origin.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Mapping

import igl
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial import Delaunay, cKDTree

from ..errors import ConfigError, ConfigTypeError
from ..mesh import FaceMesh, compact
from .artifacts import Artifacts
from .population import (
    INTENSITY_WEIGHTS,
    generated_scan,
    population_infos,
    population_rng,
    subject_ids,
    subject_index,
)
from .scan import EXPRESSIONS, FaceDataset, FaceScan, ScanInfo

__all__ = [
    "DEFAULT_RESOLUTION",
    "LANDMARK_NAMES",
    "ANNOTATION_GROUPS",
    "ACTION_UNITS",
    "EXPRESSION_RECIPES",
    "SyntheticSubject",
    "synthetic_face",
    "synthetic_population",
    "average_face_outline",
]

#: Default lattice spacing of the reference grid (mm): about 8,000 vertices.
DEFAULT_RESOLUTION = 2.0
_RESOLUTION_RANGE = (0.5, 8.0)

#: The named landmarks of every synthetic scan.
LANDMARK_NAMES = ("right_eye_outer", "left_eye_outer", "nose_tip", "right_eye_inner", "left_eye_inner")

#: BU-3DFE's 83 annotation rows by group (0-based, end exclusive), as in the database's
#: ``.bnd`` files: each eye is a loop from the inner corner (rows 0, 8) over the upper lid
#: to the outer corner (rows 4, 12) and back under the lower lid; each brow a loop from the
#: inner end along the upper edge and back along the lower edge; the nose a chain down the
#: right side (36-38), along the nostrils from right to left (42-47) and up the left side
#: (39-41); the outer lips a loop from the right corner (48) over the upper lip to the left
#: corner (54) and back; the inner lips likewise (60, 64); the contour a chain from the right
#: side at eye level round the chin (75) to the left side.  Rows 0-7 are the subject's right eye.
ANNOTATION_GROUPS = {
    "right_eye": (0, 8), "left_eye": (8, 16), "right_brow": (16, 26), "left_brow": (26, 36),
    "nose_right": (36, 39), "nose_left": (39, 42), "nostrils": (42, 48),
    "outer_lips": (48, 60), "inner_lips": (60, 68), "contour": (68, 83),
}
_EYE_ROWS = {"right_eye_inner": 0, "right_eye_outer": 4, "left_eye_inner": 8, "left_eye_outer": 12}

# --- the reference domain (mm; nose tip at the origin) -------------------------------
_T_TOP, _T_BOTTOM, _T_CENTRE = 100.0, -80.0, 10.0
_HALF_HEIGHT = (_T_TOP - _T_BOTTOM) / 2
_HALF_WIDTH = 92.0          # along the surface: ~70 mm seen from the front
_P_TOP, _P_BOTTOM = 4.0, 2.2  # superellipse exponents of the outline
_NASION_T = 42.0
_LIP_LINE_T = -33.5
_LIP_BAND = 2.0             # half-height of the band between the lips that opens into the mouth
_MOUTH_CORNER_S = 24.0
_EYE_INNER = (19.2, 33.5)
_EYE_OUTER = (49.5, 36.5)
_EYE_CENTRE = (33.0, 35.5)
_BROW = ((12.0, 52.7), (38.5, 57.5), (60.0, 48.6))  # inner, middle, outer (|s|, t)
#: Hinge of the jaw (t, z) in mm: near the ear, behind and a little below the nose tip.
_JAW_HINGE = (-5.0, -95.0)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _gauss(x, sigma):
    return np.exp(-0.5 * (x / sigma) ** 2)


def _bump(s, t, s0, t0, ss, st):
    return np.exp(-0.5 * (((s - s0) / ss) ** 2 + ((t - t0) / st) ** 2))


def _softplus(x, k):
    return k * np.logaddexp(0.0, x / k)


def _outline_half_width(t):
    """Half-width (along the surface) of the reference domain at height ``t``."""
    u = (np.asarray(t, dtype=np.float64) - _T_CENTRE) / _HALF_HEIGHT
    p = np.where(u > 0, _P_TOP, _P_BOTTOM)
    return _HALF_WIDTH * np.clip(1.0 - np.abs(u) ** p, 0.0, None) ** (1.0 / p)


def _outline_curve(n: int = 4000):
    """Dense closed polyline (n, 2) of the domain outline, counter-clockwise, no repeated point."""
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(phi), np.sin(phi)
    p = np.where(s > 0, _P_TOP, _P_BOTTOM)
    x = _HALF_WIDTH * np.sign(c) * np.abs(c) ** (2.0 / p)
    u = np.sign(s) * np.abs(s) ** (2.0 / p)
    return np.stack([x, _T_CENTRE + _HALF_HEIGHT * u], axis=1)


def _resample_closed(curve, spacing):
    """Points evenly spaced (about ``spacing`` apart) along a closed polyline."""
    closed = np.vstack([curve, curve[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    count = max(12, int(round(arc[-1] / spacing)))
    at = np.linspace(0.0, arc[-1], count, endpoint=False)
    return np.stack([np.interp(at, arc, closed[:, 0]), np.interp(at, arc, closed[:, 1])], axis=1)


def average_face_outline(resolution: float = DEFAULT_RESOLUTION):
    """The border of the average synthetic face, seen from the front, relative to its nose tip.

    Parameters
    ----------
    resolution : float
        Lattice spacing of the reference grid (mm).

    Returns
    -------
    (k, 2) float64
        The outer boundary loop's ``(x, y)`` in mm, nose tip at the origin.
    """
    scan = synthetic_face(resolution=resolution)
    loop = igl.boundary_loop(scan.mesh.F)
    return np.ascontiguousarray(scan.mesh.V[loop, :2] - scan.landmarks["nose_tip"][:2])


# --- canonical landmark and annotation positions in the reference domain -------------

def _brow_line(a):
    """Height of the brow's centre line at ``|s| = a`` (a parabola through inner, middle, outer)."""
    (a0, t0), (a1, t1), (a2, t2) = _BROW
    coeffs = np.polyfit([a0, a1, a2], [t0, t1, t2], 2)
    return np.polyval(coeffs, a)


def _annotation_reference():
    """The 83 annotation points in the reference domain, (83, 2), BU-3DFE's order."""
    rows = np.zeros((83, 2))

    def eye(side):  # side -1: right (s < 0), +1: left
        (si, ti), (so, to) = _EYE_INNER, _EYE_OUTER
        pts = []
        lam_upper = (0.0, 0.25, 0.5, 0.75, 1.0)
        for lam in lam_upper:  # inner corner, upper lid, outer corner
            pts.append((si + lam * (so - si), ti + lam * (to - ti) + 4.8 * math.sin(math.pi * lam)))
        for lam in (0.75, 0.5, 0.25):  # lower lid, back to the inner corner
            pts.append((si + lam * (so - si), ti + lam * (to - ti) - 4.2 * math.sin(math.pi * lam)))
        return [(side * s, t) for s, t in pts]

    def brow(side):
        a = np.array([12.0, 24.0, 36.0, 48.0, 60.0])
        half = np.linspace(3.5, 2.0, 5)
        upper = [(side * x, _brow_line(x) + h) for x, h in zip(a, half)]
        lower = [(side * x, _brow_line(x) - h) for x, h in zip(a[::-1], half[::-1])]
        return upper + lower

    rows[0:8] = eye(-1)
    rows[8:16] = eye(+1)
    rows[16:26] = brow(-1)
    rows[26:36] = brow(+1)
    rows[36:39] = [(-9.0, 30.0), (-11.0, 15.0), (-16.5, -2.0)]
    rows[39:42] = [(16.5, -2.0), (11.0, 15.0), (9.0, 30.0)]
    rows[42:48] = [(-14.0, -9.5), (-7.5, -11.5), (-2.5, -13.0), (2.5, -13.0), (7.5, -11.5), (14.0, -9.5)]
    m, b, c = _LIP_LINE_T, _LIP_BAND, _MOUTH_CORNER_S
    rows[48:60] = [(-c, m), (-18.0, -29.5), (-7.0, -27.0), (0.0, -27.5), (7.0, -27.0), (18.0, -29.5),
                   (c, m), (18.0, -39.0), (8.0, -42.5), (0.0, -43.0), (-8.0, -42.5), (-18.0, -39.0)]
    rows[60:68] = [(-(c - 4.0), m), (-10.0, m + b), (0.0, m + b), (10.0, m + b),
                   (c - 4.0, m), (10.0, m - b), (0.0, m - b), (-10.0, m - b)]
    rows[68:83] = _contour_reference()
    return rows


def _contour_reference(count: int = 15, inset: float = 6.0, top: float = 36.0):
    """``count`` points along the lower outline, from the right side at ``t = top`` round the chin."""
    curve = _outline_curve()
    # the counter-clockwise outline starts at s > 0 (the subject's left); start the chain at s < 0 instead
    lower = curve[curve[:, 1] <= top]
    left_start = np.argmax(np.where(lower[:, 0] < 0, lower[:, 1], -np.inf))  # the topmost point with s < 0
    lower = np.roll(lower, -left_start, axis=0)
    # inward normal of the counter-clockwise curve: rotate the tangent by +90 degrees
    tangent = np.gradient(lower, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    inward = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(lower, axis=0), axis=1))])
    at = np.linspace(0.0, arc[-1], count)
    points = np.stack([np.interp(at, arc, lower[:, i]) for i in range(2)], axis=1)
    normals = np.stack([np.interp(at, arc, inward[:, i]) for i in range(2)], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return points + inset * normals


# --- the template: reference points and their triangulation ---------------------------

@dataclass(frozen=True, eq=False)
class _Template:
    """The triangulated reference domain for one resolution."""

    st: np.ndarray                  # (n, 2) reference coordinates
    F: np.ndarray                   # (m, 3) int64, counter-clockwise seen from +z
    annotation: np.ndarray          # (83,) vertex index of each annotation row
    nose_region: np.ndarray         # indices of the vertices where the nose tip may be
    resolution: float


@functools.lru_cache(maxsize=4)
def _build_template(resolution: float) -> _Template:
    """Triangulate the reference domain (cached: the template is read-only and costs ~0.1 s)."""
    h = float(resolution)
    outline = _resample_closed(_outline_curve(), h)
    rows_dt = h * math.sqrt(3) / 2
    ts = np.arange(_T_BOTTOM + rows_dt / 2, _T_TOP, rows_dt)
    pts = []
    for k, t in enumerate(ts):
        offset = 0.5 * h if k % 2 else 0.0
        ss = np.arange(-_HALF_WIDTH - offset, _HALF_WIDTH + h, h) + offset
        pts.append(np.stack([ss, np.full_like(ss, t)], axis=1))
    lattice = np.concatenate(pts)
    inside = np.abs(lattice[:, 0]) < _outline_half_width(lattice[:, 1])
    lattice = lattice[inside]
    dense = _resample_closed(_outline_curve(), h / 8)
    lattice = lattice[cKDTree(dense).query(lattice)[0] > 0.6 * h]
    marks = np.vstack([_annotation_reference(), [[0.0, 0.0]]])
    lattice = lattice[cKDTree(marks).query(lattice)[0] > 0.45 * h]
    st = np.vstack([outline, marks, lattice])
    n_outline, n_marks = len(outline), len(marks)
    F = Delaunay(st).simplices.astype(np.int64)
    # orient counter-clockwise in (s, t): the normals of the face then point to +z
    a, b, c = st[F[:, 0]], st[F[:, 1]], st[F[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    F[cross < 0] = F[cross < 0][:, [0, 2, 1]]
    # drop the slivers Delaunay may put between three nearly collinear outline points
    area = 0.5 * np.abs(cross)
    sliver = (F < n_outline).all(axis=1) & (area < 0.05 * h * h)
    F = F[~sliver]
    st, F, new_index = compact(st, F)
    mark_index = new_index[n_outline:n_outline + n_marks]
    if (mark_index < 0).any():
        raise RuntimeError("a landmark point of the reference grid lost all its triangles")  # pragma: no cover
    annotation = mark_index[:83].copy()
    nose_region = np.flatnonzero(np.hypot(st[:, 0], st[:, 1] / 1.4) < 14.0)
    st, F = np.ascontiguousarray(st), np.ascontiguousarray(F)
    for arr in (st, F, annotation, nose_region):
        arr.flags.writeable = False
    return _Template(st, F, annotation, nose_region, h)


# --- identity ---------------------------------------------------------------------------

#: The action units the expressions are made of (FACS numbers in the names).
ACTION_UNITS = (
    "au1_inner_brow_raiser", "au2_outer_brow_raiser", "au4_brow_lowerer", "au5_upper_lid_raiser",
    "au6_cheek_raiser", "au7_lid_tightener", "au9_nose_wrinkler", "au10_upper_lip_raiser",
    "au12_lip_corner_puller", "au15_lip_corner_depressor", "au16_lower_lip_depressor",
    "au17_chin_raiser", "au20_lip_stretcher", "au24_lip_pressor", "au26_jaw_drop", "au31_jaw_clencher",
)

#: Each prototypic expression at full intensity, as gains of the action units (FACS/EMFACS recipes).
EXPRESSION_RECIPES = {
    "AN": {"au4_brow_lowerer": 1.2, "au5_upper_lid_raiser": 0.4, "au7_lid_tightener": 1.0, "au9_nose_wrinkler": 0.5,
           "au6_cheek_raiser": 0.3, "au24_lip_pressor": 1.0, "au17_chin_raiser": 1.0, "au31_jaw_clencher": 1.0},
    "DI": {"au9_nose_wrinkler": 1.2, "au10_upper_lip_raiser": 1.6, "au4_brow_lowerer": 1.2, "au6_cheek_raiser": 0.8,
           "au15_lip_corner_depressor": 0.6, "au16_lower_lip_depressor": 1.2, "au17_chin_raiser": 0.8,
           "au26_jaw_drop": 0.12},
    "FE": {"au1_inner_brow_raiser": 0.8, "au2_outer_brow_raiser": 0.5, "au4_brow_lowerer": 0.5,
           "au5_upper_lid_raiser": 1.0, "au20_lip_stretcher": 1.0, "au26_jaw_drop": 0.15,
           "au16_lower_lip_depressor": 0.6},
    "HA": {"au6_cheek_raiser": 1.0, "au12_lip_corner_puller": 1.0, "au7_lid_tightener": 0.5,
           "au10_upper_lip_raiser": 0.5, "au16_lower_lip_depressor": 0.5, "au26_jaw_drop": 0.3},
    "SA": {"au1_inner_brow_raiser": 0.7, "au4_brow_lowerer": 0.4, "au15_lip_corner_depressor": 1.4,
           "au17_chin_raiser": 1.4, "au5_upper_lid_raiser": -0.5, "au6_cheek_raiser": 0.6},
    "SU": {"au1_inner_brow_raiser": 1.0, "au2_outer_brow_raiser": 1.0, "au5_upper_lid_raiser": 1.0,
           "au26_jaw_drop": 1.0},
}

# (mean, standard deviation) of each identity parameter; the sex offsets are added to the mean.
_IDENTITY_PRIOR = {
    "size": (1.0, 0.045), "width": (1.0, 0.035), "height": (1.0, 0.035), "depth": (1.0, 0.06),
    "forehead_height": (0.0, 3.5), "forehead_slope": (0.0, 3.5), "jaw_width": (1.0, 0.06),
    "nose_length": (0.0, 3.0), "nose_width": (0.0, 0.2), "nose_projection": (24.5, 2.2),
    "nose_bridge": (1.0, 1.5), "nose_hump": (0.35, 0.25), "nose_deviation": (0.0, 1.0),
    "eye_spacing": (0.0, 1.6), "eye_depth": (1.0, 0.15), "brow_ridge": (3.0, 1.2), "brow_height": (0.0, 2.0),
    "cheek": (4.0, 1.8), "muzzle": (7.0, 1.8), "lips": (1.0, 0.2), "mouth_width": (0.0, 0.14),
    "mouth_height": (0.0, 2.0), "chin": (5.0, 2.2), "chin_height": (0.0, 4.0),
}
_SEX_OFFSET = {
    "M": {"size": 0.035, "brow_ridge": 1.2, "nose_projection": 1.2, "chin": 0.8, "jaw_width": 0.03, "lips": -0.08},
    "F": {"size": -0.035, "brow_ridge": -1.2, "nose_projection": -1.2, "chin": -0.8, "jaw_width": -0.03, "lips": 0.08},
}
# Allowed range of the relative factors (the sampled ones stay within 2.5 standard deviations).
_FACTOR_RANGES = {
    "size": (0.7, 1.3), "width": (0.7, 1.3), "height": (0.7, 1.3), "depth": (0.7, 1.3), "jaw_width": (0.7, 1.3),
    "lips": (0.2, 2.0), "eye_depth": (0.2, 2.0),
}
#: Spread (standard deviation of the log) of each subject's gain on each action unit.
_STYLE_SPREAD = 0.15


@dataclass(frozen=True)
class SyntheticSubject:
    """The identity of one synthetic subject (the defaults give the average face).

    Lengths are in mm, factors are relative to the average face.

    Parameters
    ----------
    sex : str
        ``"F"`` or ``"M"`` (only the subject id and the sampling means depend on it).
    size, width, height, depth : float
        Overall scale, and relative face width, height and depth.
    forehead_height, forehead_slope : float
        Extra forehead height (mm) and how far the top of the forehead recedes (mm).
    jaw_width : float
        Relative width of the lower face.
    nose_length, nose_width, nose_projection, nose_bridge, nose_hump, nose_deviation : float
        How much lower the nose tip sits (mm), relative widening of the nose,
        tip height above the cheeks (mm), height of the bridge at the nasion
        (mm), convexity of the dorsum, sideways deviation of the nose (mm).
    eye_spacing, eye_depth : float
        Extra half-distance between the eyes (mm) and relative depth of the eye sockets.
    brow_ridge, brow_height : float
        Height of the supraorbital ridge (mm) and how much higher the brows sit (mm).
    cheek, muzzle : float
        Prominence of the cheekbones and of the maxilla around the mouth (mm).
    lips, mouth_width, mouth_height : float
        Relative lip thickness, relative widening of the mouth, how much lower the mouth sits (mm).
    chin, chin_height : float
        Chin projection (mm) and how much lower the chin's bottom sits (mm).
    action_gains : mapping of str to float
        Gain of each action unit in :data:`ACTION_UNITS` for this subject (1 if absent).
    """

    sex: str = "F"
    size: float = 1.0
    width: float = 1.0
    height: float = 1.0
    depth: float = 1.0
    forehead_height: float = 0.0
    forehead_slope: float = 0.0
    jaw_width: float = 1.0
    nose_length: float = 0.0
    nose_width: float = 0.0
    nose_projection: float = 24.5
    nose_bridge: float = 1.0
    nose_hump: float = 0.35
    nose_deviation: float = 0.0
    eye_spacing: float = 0.0
    eye_depth: float = 1.0
    brow_ridge: float = 3.0
    brow_height: float = 0.0
    cheek: float = 4.0
    muzzle: float = 7.0
    lips: float = 1.0
    mouth_width: float = 0.0
    mouth_height: float = 0.0
    chin: float = 5.0
    chin_height: float = 0.0
    action_gains: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        if self.sex not in ("F", "M"):
            raise ConfigError(f"sex must be 'F' or 'M', got {self.sex!r}")
        for f in dataclasses.fields(self):
            if f.name in ("sex", "action_gains"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value):
                raise ConfigError(f"SyntheticSubject.{f.name} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name, (lo, hi) in _FACTOR_RANGES.items():
            if not lo <= getattr(self, name) <= hi:
                raise ConfigError(f"SyntheticSubject.{name} must lie in [{lo}, {hi}], got {getattr(self, name)}")
        gains = dict(self.action_gains)
        unknown = sorted(set(gains) - set(ACTION_UNITS))
        if unknown:
            raise ConfigError(f"unknown action unit {unknown[0]!r}; known: {', '.join(ACTION_UNITS)}")
        object.__setattr__(self, "action_gains", {k: float(v) for k, v in gains.items()})

    @classmethod
    def sample(cls, rng: np.random.Generator, *, sex: str | None = None) -> "SyntheticSubject":
        """A random subject: parameters drawn from their anthropometric distributions.

        Parameters
        ----------
        rng : numpy.random.Generator
        sex : {"F", "M"}, optional
            Drawn with equal odds if not given.
        """
        if sex is None:
            sex = "F" if rng.random() < 0.5 else "M"
        if sex not in _SEX_OFFSET:
            raise ConfigError(f"sex must be 'F' or 'M', got {sex!r}")
        values = {}
        for name, (mean, std) in _IDENTITY_PRIOR.items():
            mean += _SEX_OFFSET[sex].get(name, 0.0)
            values[name] = mean + std * float(np.clip(rng.standard_normal(), -2.5, 2.5))
        gains = {au: float(np.exp(_STYLE_SPREAD * np.clip(rng.standard_normal(), -2.5, 2.5))) for au in ACTION_UNITS}
        return cls(sex=sex, action_gains=gains, **values)


# --- geometry of a face -------------------------------------------------------------------

_MIDLINE = PchipInterpolator(
    [-80.0, -70.0, -55.0, -40.0, -20.0, 0.0, 15.0, 30.0, 45.0, 60.0, 80.0, 90.0, 100.0],
    [-40.0, -33.5, -30.5, -27.5, -25.5, -25.0, -24.5, -22.5, -20.0, -19.0, -21.5, -23.5, -27.0],
)


def _lateral_radius(t, jaw_width):
    """Half-width (mm) of the base's elliptic cross-section at height ``t``: narrower at the jaw."""
    r = np.clip((-10.0 - t) / (-10.0 - _T_BOTTOM), 0.0, 1.0)
    upper = np.clip((t - 60.0) / 40.0, 0.0, 1.0)
    narrowing = min(0.62 / jaw_width, 0.7)
    return 74.0 * (1.0 - narrowing * r ** 1.8) * (1.0 - 0.05 * upper ** 2)


def _lateral_angle(theta, knee: float = 1.15, limit: float = 1.5):
    """``theta`` (rad), bent smoothly below ``limit`` < pi/2 so the sides of the face never fold over."""
    span = limit - knee
    return np.where(theta < knee, theta, knee + span * np.tanh((theta - knee) / span))


def _warp(s, t, p: SyntheticSubject):
    """Move the reference coordinates to the subject's feature positions (a smooth, small warp)."""
    s1 = (s
          + p.eye_spacing / 20.0 * s * _gauss(s, 33.0) * _gauss(t - 36.0, 16.0)
          + p.nose_width * s * _gauss(s, 12.0) * _gauss(t + 2.0, 18.0)
          + p.mouth_width * s * _gauss(s, 24.0) * _gauss(t - _LIP_LINE_T, 10.0)
          + p.nose_deviation * _gauss(s, 14.0) * _smoothstep((_NASION_T - t) / 30.0) * _smoothstep((t + 20.0) / 10.0))
    tip_band = np.where(t >= 0, 1.0 - _smoothstep(t / _NASION_T), 1.0 - _smoothstep(-t / (-_LIP_LINE_T)))
    mouth_band = np.where(t >= _LIP_LINE_T, 1.0 - _smoothstep((t - _LIP_LINE_T) / (-_LIP_LINE_T)),
                          1.0 - _smoothstep((_LIP_LINE_T - t) / (_LIP_LINE_T - _T_BOTTOM)))
    t1 = (t
          - p.nose_length * tip_band * _gauss(s, 35.0)
          - p.mouth_height * mouth_band * _gauss(s, 45.0)
          - p.chin_height * _smoothstep((_LIP_LINE_T - t) / (_LIP_LINE_T - _T_BOTTOM))
          + p.brow_height * _gauss(t - 52.0, 8.0) * (1.0 - _smoothstep((np.abs(s) - 55.0) / 20.0))
          + p.forehead_height * _smoothstep((t - 55.0) / (_T_TOP - 55.0)))
    return s1, t1


def _heights(s, t, p: SyntheticSubject):
    """The anatomical features, as heights (mm, along +z) over the base, at reference coordinates."""
    a = np.abs(s)
    # nose: a dorsum rising from the nasion to the tip, a steep underside, wider towards the alae
    up = _softplus(_NASION_T - t, 3.0) / _NASION_T
    up = 1.0 - _softplus(1.0 - up, 0.06)  # a smooth min(up, 1): the dorsum stops rising at the tip
    dorsum = p.nose_bridge + (p.nose_projection - 2.0 - p.nose_bridge) * (up + p.nose_hump * up * (1.0 - up))
    underside = 1.0 / (1.0 + np.exp(-(t + 7.5) / 1.3))
    width = 6.5 + 4.2 * _smoothstep((30.0 - t) / 35.0)
    above_nasion = _smoothstep((t - _NASION_T + 2.0) / 12.0)  # the bridge blends into the glabella
    profile = np.clip(dorsum, 0.0, None) * underside * (1.0 - above_nasion) + 2.0 * _bump(s, t, 0.0, 0.6, 5.0, 4.0)
    nose = profile * np.exp(-0.5 * np.abs(s / width) ** 2.5)
    alae = 4.0 * _bump(a, t, 12.5, -5.0, 5.0, 4.5)
    # eyes: socket (deepest at the inner corner), eyeball under the lids, the lid fissure
    (si, ti), (so, to) = _EYE_INNER, _EYE_OUTER
    lam = np.clip((a - si) / (so - si), 0.0, 1.0)
    fissure = 0.8 * _gauss(t - (ti + lam * (to - ti)), 1.0) * (1.0 - _smoothstep(np.abs(2 * lam - 1) * 1.2 - 0.2))
    sockets = -p.eye_depth * (7.5 * _bump(a, t, 31.0, 35.0, 13.0, 9.0) + 4.0 * _bump(a, t, 20.0, 33.0, 6.0, 6.0))
    eyeballs = 3.0 * _bump(a, t, *_EYE_CENTRE, 8.0, 6.0)
    brows = p.brow_ridge * _gauss(t - _brow_line(np.clip(a, 8.0, 62.0)), 6.0) * (1.0 - _smoothstep((a - 55.0) / 15.0))
    cheeks = p.cheek * (_bump(a, t, 46.0, 8.0, 16.0, 13.0) + 0.8 * _bump(a, t, 62.0, 14.0, 9.0, 14.0)) \
        + 3.0 * _bump(a, t, 50.0, 47.0, 9.0, 8.0)
    temples = -3.0 * _bump(a, t, 62.0, 45.0, 12.0, 14.0)
    # mouth: the maxilla's protrusion, the two lips, the line where they meet
    muzzle = p.muzzle * _bump(s, t, 0.0, -30.0, 21.0, 20.0)
    lips = p.lips * (2.5 * _bump(s, t, 0.0, -29.5, 13.0, 2.6) + 3.0 * _bump(s, t, 0.0, -38.5, 12.0, 3.3))
    lip_line = -2.2 * _bump(s, t, 0.0, _LIP_LINE_T, 14.0, 1.3)
    chin = p.chin * _bump(s, t, 0.0, -62.0, 13.0, 9.0) - 2.0 * _bump(s, t, 0.0, -48.0, 14.0, 3.5)
    forehead = -p.forehead_slope * _smoothstep((t - 50.0) / 50.0) ** 2
    return (nose + alae + sockets - fissure + eyeballs + brows + cheeks + temples + muzzle + lips
            + lip_line + chin + forehead)


def _neutral(template: _Template, p: SyntheticSubject):
    """Vertices (n, 3) of the subject's neutral face."""
    s, t = template.st[:, 0], template.st[:, 1]
    s1, t1 = _warp(s, t, p)
    # the base's cross-section and midline follow the anatomy (reference t), not the warped height
    radius = _lateral_radius(t, p.jaw_width)
    theta = np.sign(s1) * _lateral_angle(np.abs(s1) / radius)
    x = radius * np.sin(theta)
    z = _MIDLINE(t) + 1.1 * radius * (np.cos(theta) - 1.0) + _heights(s, t, p)
    scale = np.array([p.size * p.width, p.size * p.height, p.size * p.depth])
    return np.stack([x, t1, z], axis=1) * scale


# --- expressions ------------------------------------------------------------------------------

def _jaw_weight(s, t):
    """How much of the jaw's rotation each point follows: 1 below the lips, 0 above, open along the lip line.

    Between the mouth corners the weight jumps from 0 to 1 across the band
    between the lips (which opens into the mouth); beside the mouth it grows
    slowly from the cheekbones down to the jaw, and a little of the motion
    drags the skin above the lips.
    """
    a = np.abs(s)
    across_lips = _smoothstep((_LIP_LINE_T + _LIP_BAND - t) / (2 * _LIP_BAND))
    drag = 0.15 * np.exp(-np.clip(t - _LIP_LINE_T, 0.0, None) / 25.0)
    centre = across_lips + (1.0 - across_lips) * drag
    cheeks = _smoothstep((35.0 - t) / 90.0)
    lateral = _smoothstep((a - (_MOUTH_CORNER_S - 6.0)) / 14.0)
    return (1.0 - lateral) * centre + lateral * cheeks


def _forehead_profile(t, brow_t=50.0, keep=0.85):
    """Vertical profile of the forehead's motion: a bump at the brows, most of it carried to the hairline."""
    above = keep + (1.0 - keep) * (1.0 - _smoothstep((t - brow_t) / 50.0))
    return np.where(t < brow_t, _gauss(t - brow_t, 9.0), above)


def _action_fields(s, t, V, scale):
    """Full-intensity displacement (n, 3) of each action unit, for a face of relative size ``scale``."""
    a = np.abs(s)
    side = np.sign(s)
    zeros = np.zeros(len(s))

    def vec(dx, dy, dz):
        return np.stack([dx + zeros, dy + zeros, dz + zeros], axis=1) * scale

    above_lips = _smoothstep((t - (_LIP_LINE_T - _LIP_BAND)) / (2 * _LIP_BAND))
    below_lips = 1.0 - above_lips
    forehead = _forehead_profile(t)
    inner_brow = _gauss(a - 8.0, 24.0) * forehead
    outer_brow = _gauss(a - 46.0, 20.0) * forehead
    lowered_brow = _gauss(a - 18.0, 26.0) * _forehead_profile(t, keep=0.6)
    knit = _gauss(a - 25.0, 14.0) * _gauss(t - 50.0, 9.0)
    upper_lid = _gauss(a - 33.0, 9.0) * _gauss(t - 40.0, 3.5)
    lower_lid = _gauss(a - 33.0, 9.0) * _gauss(t - 29.5, 4.5)
    cheek = _bump(a, t, 46.0, 12.0, 24.0, 18.0)
    nose_side = _bump(a, t, 12.0, 2.0, 12.0, 15.0)
    nasolabial = _bump(a, t, 22.0, -16.0, 12.0, 10.0)
    # the upper lip rises as a whole; above it the lift fades slowly, so the skin under the nose bunches, not folds
    upper_lip = _gauss(s, 22.0) * above_lips * (1.0 - _smoothstep((t + 27.0) / 50.0))
    lower_lip = _gauss(s, 18.0) * below_lips * _gauss(t + 42.0, 10.0)
    lips = _gauss(s, 18.0) * _gauss(t + 40.0, 10.0)  # both lips, moving together
    corners = _bump(a, t, _MOUTH_CORNER_S + 2.0, _LIP_LINE_T + 1.0, 14.0, 14.0)
    cheek_pull = _bump(a, t, 48.0, -15.0, 24.0, 24.0)
    chin = _bump(s, t, 0.0, -55.0, 28.0, 22.0)
    masseter = _bump(a, t, 58.0, -35.0, 16.0, 24.0)

    fields = {
        "au1_inner_brow_raiser": vec(0.0, 7.0 * inner_brow, 0.8 * inner_brow),
        "au2_outer_brow_raiser": vec(0.0, 7.0 * outer_brow, 0.5 * outer_brow),
        "au4_brow_lowerer": vec(-side * 3.0 * knit, -5.0 * lowered_brow, 0.8 * knit),
        "au5_upper_lid_raiser": vec(0.0, 2.5 * upper_lid, 0.3 * upper_lid),
        "au6_cheek_raiser": vec(side * 3.0 * cheek, 4.0 * cheek + 1.5 * lower_lid, 1.5 * cheek),
        "au7_lid_tightener": vec(0.0, 1.8 * lower_lid - 0.4 * upper_lid, 0.5 * lower_lid),
        "au9_nose_wrinkler": vec(-side * 1.0 * nose_side, 4.5 * nose_side, -0.5 * nose_side),
        "au10_upper_lip_raiser": vec(0.0, 6.5 * upper_lip + 3.0 * nasolabial, -1.0 * upper_lip + 1.0 * nasolabial),
        "au12_lip_corner_puller": vec(side * (8.5 * corners + 4.0 * cheek_pull + 2.0 * masseter),
                                      9.0 * corners + 5.0 * cheek_pull + 8.0 * masseter,
                                      -12.0 * corners + 1.0 * cheek_pull - 4.0 * masseter),
        "au15_lip_corner_depressor": vec(side * 0.5 * corners, -3.5 * corners, -0.5 * corners),
        "au16_lower_lip_depressor": vec(0.0, -5.0 * lower_lip, 1.5 * lower_lip),
        "au17_chin_raiser": vec(0.0, 5.5 * chin, 4.5 * chin),
        "au20_lip_stretcher": vec(side * (5.5 * corners + 1.5 * masseter), 0.5 * corners - 2.0 * chin - 2.5 * masseter,
                                  -8.0 * corners - 1.5 * masseter),
        "au24_lip_pressor": vec(-side * 1.5 * corners, 3.5 * lips + 2.0 * corners, 0.8 * lips),
        "au31_jaw_clencher": vec(side * 2.5 * masseter, 1.0 * masseter, 1.5 * masseter),
    }
    fields["au26_jaw_drop"] = _jaw_field(s, t, V, scale)
    return fields


def _jaw_field(s, t, V, scale, angle: float = 0.35):
    """The jaw drop: the lower face rotates about the hinge, the lip line opens into a cavity."""
    weight = _jaw_weight(s, t)
    hinge_y, hinge_z = _JAW_HINGE[0] * scale, _JAW_HINGE[1] * scale
    dy, dz = V[:, 1] - hinge_y, V[:, 2] - hinge_z
    phi = angle * weight
    # opening the mouth turns the chin down and back: a rotation about the +x axis by phi
    ry = dy * np.cos(phi) - dz * np.sin(phi)
    rz = dy * np.sin(phi) + dz * np.cos(phi)
    D = np.stack([np.zeros_like(dy), ry - dy, rz - dz], axis=1)
    across_lips = _smoothstep((_LIP_LINE_T + _LIP_BAND - t) / (2 * _LIP_BAND))
    cavity = 4.0 * across_lips * (1.0 - across_lips) * _gauss(s, 0.55 * _MOUTH_CORNER_S)
    D[:, 2] -= 0.5 * angle * 85.0 * scale * cavity
    return D


def _expression_displacement(template: _Template, p: SyntheticSubject, V, expression: str):
    """Full-intensity displacement (n, 3) of ``expression`` on the subject's neutral face ``V``."""
    s, t = template.st[:, 0], template.st[:, 1]
    fields = _action_fields(s, t, V, p.size)
    D = np.zeros_like(V)
    for au, gain in EXPRESSION_RECIPES[expression].items():
        D += gain * p.action_gains.get(au, 1.0) * fields[au]
    return D


# --- public entry points ----------------------------------------------------------------------

def _check_resolution(resolution) -> float:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.integer, np.floating)):
        raise ConfigTypeError(f"resolution must be a number of millimetres, got {resolution!r}")
    lo, hi = _RESOLUTION_RANGE
    if not (lo <= resolution <= hi):
        raise ConfigError(f"resolution must lie in [{lo}, {hi}] mm, got {resolution!r}")
    return float(resolution)


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ConfigTypeError(f"seed must be an integer, got {seed!r}")
    return int(seed)


def _check_labels(expression, intensity):
    if expression not in EXPRESSIONS:
        raise ConfigError(f"expression must be one of {', '.join(EXPRESSIONS)}, got {expression!r}")
    if isinstance(intensity, bool) or not isinstance(intensity, (int, np.integer)) or not 0 <= intensity <= 4:
        raise ConfigError(f"intensity must be an integer from 0 to 4, got {intensity!r}")
    if (expression == "NE") != (intensity == 0):
        raise ConfigError(f"intensity 0 is for the neutral expression only, got {expression} at {intensity}")


def _make_scan(template, subject: SyntheticSubject, info: ScanInfo, artifacts: Artifacts, seed: int):
    """Generate one scan; the artifacts are seeded by ``(seed, subject id, expression, intensity)``."""
    V = _neutral(template, subject)
    if info.intensity:
        V = V + INTENSITY_WEIGHTS[info.intensity] * _expression_displacement(template, subject, V, info.expression)
    region = template.nose_region
    tip = int(region[np.argmax(V[region, 2])])
    landmarks = {name_: V[template.annotation[row]] for name_, row in _EYE_ROWS.items()}
    landmarks["nose_tip"] = V[tip]
    landmarks = {k: landmarks[k] for k in LANDMARK_NAMES}
    mesh = FaceMesh(V, template.F, landmarks, f"{info.source} {info.key}")
    return generated_scan(info, mesh, V[template.annotation], artifacts, seed)


def synthetic_face(subject: SyntheticSubject | None = None, expression: str = "NE", intensity: int = 0, *,
                   resolution: float = DEFAULT_RESOLUTION, artifacts=None, seed: int = 0,
                   subject_id: str = "F0001") -> FaceScan:
    """One synthetic face scan.

    Parameters
    ----------
    subject : SyntheticSubject, optional
        The identity; the average face if not given.
    expression : str
        One of ``NE AN DI FE HA SA SU``.
    intensity : int
        0 for ``NE``, else 1 (low) to 4 (highest).
    resolution : float
        Lattice spacing of the reference grid (mm), about the mean edge
        length: 2.0 gives about 8,000 vertices.
    artifacts : Artifacts or mapping, optional
        Scanner artifacts to add (none by default).
    seed : int
        Seeds the artifacts.
    subject_id : str
        The id recorded in the scan's labels.

    Returns
    -------
    FaceScan
        ``mesh.V`` (n, 3) float64 in mm, ``mesh.F`` (m, 3) int64, the landmarks
        in :data:`LANDMARK_NAMES` and an (83, 3) ``annotation``.

    Examples
    --------
    >>> scan = synthetic_face(expression="HA", intensity=4)
    >>> scan.key, scan.mesh.n_vertices > 5000
    ('F0001_HA04', True)
    >>> bool(scan.landmarks["right_eye_outer"][0] < 0 < scan.landmarks["left_eye_outer"][0])
    True
    """
    if subject is None:
        subject = SyntheticSubject()
    if not isinstance(subject, SyntheticSubject):
        raise TypeError(f"subject must be a SyntheticSubject, got {type(subject).__name__}")
    _check_labels(expression, intensity)
    seed = _check_seed(seed)
    template = _build_template(_check_resolution(resolution))
    info = ScanInfo(str(subject_id), expression, int(intensity), f"synthetic(seed={seed})", {"sex": subject.sex})
    return _make_scan(template, subject, info, Artifacts.coerce(artifacts), seed)


def synthetic_population(subjects: int = 6, *, seed: int = 0, artifacts=None,
                         resolution: float = DEFAULT_RESOLUTION) -> FaceDataset:
    """The built-in synthetic population, in BU-3DFE's layout.

    Parameters
    ----------
    subjects : int
        Number of subjects (at least 1); each has 25 scans: ``NE`` and
        ``AN DI FE HA SA SU`` at intensities 1-4.
    seed : int
        Decides everything: the subjects' sexes and identities, their
        expression styles and the artifacts.  Subject ``i``'s scans do not
        depend on how many subjects are asked for.
    artifacts : Artifacts or mapping, optional
        Scanner artifacts added to every scan (each scan its own draw).
    resolution : float
        Lattice spacing of the reference grid (mm); see :func:`synthetic_face`.

    Returns
    -------
    FaceDataset
        ``25 * subjects`` scans, generated when indexed; subject ids
        ``"F0001"``, ``"M0002"``, ... (the letter is the sex).

    Examples
    --------
    >>> faces = synthetic_population(2, seed=7)
    >>> len(faces), len(faces.subjects)
    (50, 2)
    >>> [info.key[-4:] for info in faces.select(subjects=1, expressions=["NE", "SU"], intensities=[4]).infos]
    ['NE00', 'SU04']
    >>> again = synthetic_population(2, seed=7)  # generated anew, bit for bit
    >>> bool((faces[30].mesh.V == again[30].mesh.V).all())
    True
    """
    seed = _check_seed(seed)
    ids = subject_ids(subjects, seed)
    template = _build_template(_check_resolution(resolution))
    artifacts = Artifacts.coerce(artifacts)
    source = f"synthetic(seed={seed})"
    people = {sid: _sample_subject(seed, sid) for sid in ids}

    def load(info: ScanInfo) -> FaceScan:
        return _make_scan(template, people[info.subject], info, artifacts, seed)

    name = f"synthetic population (seed {seed}, {len(ids)} subjects)"
    return FaceDataset(population_infos(ids, source), load, name=name)


def _sample_subject(seed: int, subject: str) -> SyntheticSubject:
    return SyntheticSubject.sample(population_rng(seed, subject_index(subject), "identity"), sex=subject[0])
