"""Reference points from the geometry alone: the outer eye corners and the nose tip of a face in any pose.

3PRL needs three reference points.  Databases such as BU-3DFE and Bosphorus
ship them; FRGC, and most scans a researcher captures, do not.
:func:`detect` finds them on a triangle mesh in millimetres,
whatever its rotation and position, by fitting the built-in average face
(:func:`tprl.data.synthetic.synthetic_face` with the average identity: the
only template the package may ship) and refining each point locally:

1. **Global fit.**  The fit runs on the largest piece of surface as large
   as a face, with the small pieces within 10 mm of it (a sensor's stray
   fragments, hundreds of mm away, would move the scan's centre and axes).
   The scan is sampled uniformly by area.  Its least-variance principal
   axis is the face's depth direction, with the sign of the area-weighted
   mean normal when the surface is consistently oriented (both signs
   otherwise); eight "up" directions are tried about it.  Two searches
   start from them: a short trimmed similarity ICP of scan samples onto a
   coarse template (only the closest :attr:`DetectConfig.trim` of the pairs
   count), its three best refined on more samples; and a rigid fit of the
   template's core onto the scan with its nose tip on each *candidate nose
   tip* (the most prominent local peaks along the frontal direction that
   surface surrounds), its best four kept: on a whole capture (hair, neck,
   shoulders) only the scan surface near the template counts.
2. **Face fit.**  The fine template's *core* (eyes, nose, cheeks and
   forehead: the parts expressions move least) is fitted to the scan from
   each candidate, template to scan (the scan's extra parts never pull),
   with three scales (width, height and depth vary from face to face
   independently); the fit whose whole face (mouth and chin too) ends
   closest to the scan, by an RMS distance capped at :attr:`DetectConfig.near`
   (no pose leaves part of the template off the scan for free), is refined.
3. **Local refinement.**  A patch of the template around each eye (its
   socket and eyeball, the eye's most distinctive shape) is fitted to the
   scan on its own, with its own scales, and the nose patch rigidly,
   starting from the face fit, so that each point follows its own anatomy
   (eye spacing, nose length); an eye region mostly missing (a stereo
   scan's eye is often a hole) keeps the face fit's corner.  The nose tip is then the most prominent
   point of the scan along the fitted frontal direction near the refined
   template tip (heights smoothed over :attr:`DetectConfig.tip_smoothing`
   mm, so that noise does not decide), as the built-in and FRGC readers
   define it; each eye corner is its refined template corner, moved onto the
   scan surface.
4. **Checks.**  A mesh is refused (:class:`LandmarkDetectionError`, naming
   it and why) when the fitted width rests on the bounds of a
   human face's width in millimetres (a sphere, a plane, a blob, the back
   of a head, a mesh in metres: :func:`with_detected_landmarks` converts
   metres and inches), when the template core lies too far from the
   scan (:attr:`DetectConfig.max_residual`), when the scan does not cover
   the template's nose (a nose cut off) or next to none of an eye region, when a refinement
   moved a point implausibly far, when the eye corners are not near mirror
   images of each other, or when a second face is found (a second piece of
   surface, or beside the first on the same piece).  The
   :attr:`DetectedLandmarks.confidence` summarises the residual and the
   coverage in ``[0, 1]``.

The options were chosen on built-in faces, revision 3's search changes on
the University of York development scans (people 00024-00119); the README
gives the errors on built-in raw scans, on Surrey faces and on real scans
with true landmarks (other populations).  Every
random choice (the area samples) is seeded by :attr:`DetectConfig.seed`: the
same mesh gives the same points.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from tprl.config import with_overrides
from tprl.distances import kabsch
from tprl.errors import ConfigError, LandmarkError
from tprl.mesh import REFERENCE_LANDMARKS, FaceMesh, connected_components

__all__ = [
    "DetectConfig",
    "DetectedLandmarks",
    "LandmarkDetectionError",
    "Similarity",
    "DETECTOR_REVISION",
    "UNITS",
    "detect",
    "with_detected_landmarks",
]

logger = logging.getLogger(__name__)

#: The units a scan may come in, with their size in millimetres, in the order :func:`with_detected_landmarks`
#: tries them: a scan that holds no face in millimetres is tried as metres, then inches (centimetres are
#: not tried: a face in centimetres is also a plausible size in inches).
UNITS = {"mm": 1.0, "m": 1000.0, "inch": 25.4}

#: The detector's revision: part of the cache key of anything built from detected landmarks.
DETECTOR_REVISION = 4


class LandmarkDetectionError(LandmarkError):
    """No face could be found in a mesh, or not reliably enough to trust its reference points."""


@dataclass(frozen=True)
class DetectConfig:
    """How :func:`detect` searches.

    Parameters
    ----------
    samples : int
        Scan points (uniform by area) used by the global fit.
    turns : int
        Candidate "up" directions tried about each candidate frontal direction.
    trim : float
        Fraction of the closest point pairs that count in each step of the
        global fit (scan onto template: the scan may hold hair, neck, ears), in (0, 1].
    robust_scale : float or None
        Scale (mm) of Geman-McClure weights in the template-to-scan fits (a
        pair ``d`` mm apart counts ``1 / (1 + (d / robust_scale)^2)``, the scale
        shrinking from 4x to 1x over the iterations); None (the default) weighs
        every pair alike.  Plain least squares found the points best on the
        built-in faces (median eye-corner error 1.9 mm, against 2.1-2.6 mm
        with scales of 3-8 mm): the fits are template to scan, so the scan's
        extra parts never pull, and a hole only moves a few pairs.
    iterations : int
        ICP iterations of each refinement.
    min_scale, max_scale : float
        Range of the template's width scale: a face in millimetres is 0.8-1.25
        times as wide as the average face.  The height may reach 0.95-1.12
        times this range (raised brows, an open mouth), the depth 0.85-1.2
        times.  A scan in metres or inches is refused, not rescaled.
    max_residual : float
        Largest trimmed RMS distance (mm) between the template core and the scan
        for a face to be accepted.
    min_coverage : float
        Smallest fraction of the template's nose region, and of each eye
        region, that must have scan surface within :attr:`near` mm.
    near : float
        Distance (mm) within which a template point counts as covered by the
        scan: larger than faces differ from the template (a nose 3 mm longer),
        smaller than what a missing part leaves (a nose cut off, 15-20 mm).
    patch_radius : float
        Radius (mm) of the template patches fitted locally around each point.
    max_refinement : float
        Largest distance (mm) a local refinement may move a point from the
        face fit before the detection is refused.
    max_asymmetry : float
        Largest distance (mm) between one eye corner and the mirror image of
        the other about the fitted face's midplane: faces are nearly symmetric,
        so a larger gap means one corner is wrong.
    tip_radius : float
        Radius (mm) around the refined template tip searched for the most
        prominent point.
    tip_smoothing : float
        Standard deviation (mm) of the Gaussian over which heights are averaged
        when looking for the most prominent point.
    min_confidence : float
        Detections with a lower :attr:`DetectedLandmarks.confidence` are refused.
        On 150 built-in scans (seed 0, raw and clean) the confidences were 0.94
        or more, except the four scans of one subject's strongest disgust
        (0.27-0.33: the nose wrinkled out of the template's shape), one of
        which had its nose tip 23 mm off: 0.5 refuses those.
    seed : int
        Seeds the area samples.
    """

    samples: int = 1500
    turns: int = 8
    trim: float = 0.7
    iterations: int = 25
    min_scale: float = 0.8
    max_scale: float = 1.25
    robust_scale: float | None = None
    max_residual: float = 3.0
    min_coverage: float = 0.35
    near: float = 6.0
    patch_radius: float = 24.0
    max_refinement: float = 15.0
    max_asymmetry: float = 8.0
    tip_radius: float = 12.0
    tip_smoothing: float = 1.5
    min_confidence: float = 0.5
    seed: int = 0

    def __post_init__(self):
        for name in ("samples", "turns", "iterations", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < (0 if name == "seed" else 1):
                raise ConfigError(f"DetectConfig.{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.samples < 100:
            raise ConfigError(f"DetectConfig.samples must be at least 100, got {self.samples}")
        for name in ("trim", "min_scale", "max_scale", "max_residual", "min_coverage", "near", "patch_radius",
                     "max_refinement", "max_asymmetry", "tip_radius", "tip_smoothing", "min_confidence"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ConfigError(f"DetectConfig.{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"DetectConfig.{name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.robust_scale is not None:
            if isinstance(self.robust_scale, bool) or not isinstance(self.robust_scale, (int, float, np.integer,
                                                                                          np.floating)):
                raise ConfigError(f"DetectConfig.robust_scale must be a number or None, got {self.robust_scale!r}")
            if not math.isfinite(self.robust_scale) or self.robust_scale <= 0:
                raise ConfigError(f"DetectConfig.robust_scale must be a finite number > 0, got {self.robust_scale!r}")
            object.__setattr__(self, "robust_scale", float(self.robust_scale))
        for name in ("trim", "min_coverage", "min_confidence"):
            if getattr(self, name) > 1:
                raise ConfigError(f"DetectConfig.{name} is a fraction and must be at most 1, got {getattr(self, name)}")
        if self.trim == 0 or self.min_scale == 0 or self.near == 0 or self.patch_radius == 0 or self.tip_radius == 0:
            raise ConfigError("DetectConfig.trim, min_scale, near, patch_radius and tip_radius must be > 0")
        if self.min_scale > self.max_scale:
            raise ConfigError(f"DetectConfig.min_scale {self.min_scale} is above max_scale {self.max_scale}")


@dataclass(frozen=True)
class Similarity:
    """The map ``x -> R @ (scale * x) + t`` from template to scan coordinates.

    ``scale`` is one number, or three (along the template's axes: the face's
    width, height and depth, which vary from face to face independently).
    """

    scale: np.ndarray
    R: np.ndarray
    t: np.ndarray

    def apply(self, X):
        """Map points ``X`` (n, 3) or (3,)."""
        return (np.asarray(X) * self.scale) @ self.R.T + self.t

    def inverse_apply(self, Y):
        """Map scan points ``Y`` back to template coordinates."""
        return ((np.asarray(Y) - self.t) @ self.R) / self.scale

    @property
    def mean_scale(self) -> float:
        return float(np.exp(np.mean(np.log(np.broadcast_to(self.scale, 3)))))

    @property
    def frontal(self) -> np.ndarray:
        """The face's frontal direction in the scan (the template's +z)."""
        return self.R[:, 2].copy()

    @property
    def up(self) -> np.ndarray:
        """The face's up direction in the scan (the template's +y)."""
        return self.R[:, 1].copy()


@dataclass(frozen=True, eq=False)
class DetectedLandmarks:
    """The reference points found on a mesh, and how much to trust them.

    Attributes
    ----------
    points : dict of str to (3,) float64
        ``right_eye_outer``, ``left_eye_outer`` and ``nose_tip``, on the scan surface.
    vertices : (3,) int64
        The scan vertex nearest to each point, in :data:`~tprl.mesh.REFERENCE_LANDMARKS` order.
    confidence : float
        In ``[0, 1]``: 1 for a template core within a millimetre of the scan with
        every region covered, falling to 0 at :attr:`DetectConfig.max_residual`
        or :attr:`DetectConfig.min_coverage`.
    residual : float
        Trimmed RMS distance (mm) between the fitted template core and the scan.
    coverage : dict of str to float
        Fraction of each template region (``core``, ``nose``, ``right_eye``,
        ``left_eye``) with scan surface within :attr:`DetectConfig.near` mm.
    refinement : dict of str to float
        How far (mm) the local refinement moved each point from the upper-face fit.
    pose : Similarity
        The fitted map from the template (x: subject's left, y: up, z: frontal,
        nose tip at the origin) to the scan.
    unit : str
        The scan's unit: ``"mm"``, or (from :func:`with_detected_landmarks`)
        the unit of :data:`UNITS` it was found to be in and converted from.
    """

    points: dict
    vertices: np.ndarray
    confidence: float
    residual: float
    coverage: dict
    refinement: dict
    pose: Similarity = field(repr=False)
    unit: str = "mm"

    def record(self) -> dict:
        """What the outputs keep of a detection (JSON-ready): the points are marked as detected."""
        return {
            "source": "detected", "detector_revision": DETECTOR_REVISION, "unit": self.unit,
            "confidence": round(self.confidence, 4), "residual_mm": round(self.residual, 4),
            "points": {name: [round(float(v), 6) for v in self.points[name]] for name in REFERENCE_LANDMARKS},
        }

    def as_array(self) -> np.ndarray:
        """The points as a (3, 3) array in :data:`~tprl.mesh.REFERENCE_LANDMARKS` order."""
        return np.stack([self.points[name] for name in REFERENCE_LANDMARKS])

    def summary(self) -> str:
        """One line per point, and the fit's figures, for the CLI."""
        lines = [f"confidence {self.confidence:.2f}, template residual {self.residual:.2f} mm, "
                 f"scale {self.pose.mean_scale:.3f}, coverage "
                 + ", ".join(f"{k} {v:.0%}" for k, v in self.coverage.items())]
        for name in REFERENCE_LANDMARKS:
            p = self.points[name]
            lines.append(f"  {name:<16} {p[0]:10.3f} {p[1]:10.3f} {p[2]:10.3f}   "
                         f"(refined by {self.refinement[name]:.1f} mm)")
        return "\n".join(lines)


# -- the template -------------------------------------------------------------------------

#: Lattice spacing (mm) of the coarse template (global fit) and the fine one (refinement).
_COARSE_RESOLUTION = 4.0
_FINE_RESOLUTION = 2.0
#: The template core: within this distance (mm) of the nose tip, above this height (mm).
_CORE_RADIUS = 65.0
_CORE_BOTTOM = -12.0
#: Where each refinement patch is centred: the eye's centre for the eye corners (the socket and
#: eyeball are the eye's most distinctive shape), the tip for the nose.
_PATCH_CENTRES = {
    "right_eye_outer": lambda m: (m["right_eye_outer"] + m["right_eye_inner"]) / 2,
    "left_eye_outer": lambda m: (m["left_eye_outer"] + m["left_eye_inner"]) / 2,
    "nose_tip": lambda m: m["nose_tip"],
}
#: Range of a patch's scales, relative to the face fit's.
_PATCH_SCALE = (0.85, 1.18)
#: Radius (mm) of the nose and eye regions whose coverage is checked.
_REGION_RADIUS = 12.0
#: An eye region with less surface than this is refused (cut off); with less than :data:`_REFINE_COVERAGE`,
#: its corner is the face fit's, not refined on the little there is (a stereo scan's eye is often a hole).
_MIN_EYE_COVERAGE = 0.1
_REFINE_COVERAGE = 0.5


@dataclass(frozen=True, eq=False)
class _Template:
    points: np.ndarray           # (n, 3) the template's vertices, nose tip at the origin
    core: np.ndarray             # (n,) bool
    landmarks: dict              # name -> (3,)
    tree: cKDTree


@functools.lru_cache(maxsize=2)
def _template(resolution: float) -> _Template:
    """The built-in average face as a template, nose tip at the origin (cached: read-only)."""
    from tprl.data.synthetic import synthetic_face

    scan = synthetic_face(resolution=resolution)
    tip = scan.landmarks["nose_tip"]
    points = np.ascontiguousarray(scan.mesh.V - tip)
    landmarks = {name: scan.landmarks[name] - tip for name in scan.landmarks}
    core = (np.linalg.norm(points, axis=1) < _CORE_RADIUS) & (points[:, 1] > _CORE_BOTTOM)
    points.flags.writeable = False
    core.flags.writeable = False
    return _Template(points, core, landmarks, cKDTree(points))


# -- the public entry ---------------------------------------------------------------------


def detect(mesh: FaceMesh, config: DetectConfig | None = None, **overrides) -> DetectedLandmarks:
    """Find the outer eye corners and the nose tip of a face from its geometry alone.

    Parameters
    ----------
    mesh : FaceMesh
        A face scan in millimetres, in any pose; its own landmarks are ignored.
        Raw scans are best cleaned first (spikes, fragments:
        :meth:`tprl.preprocess.PreprocessConfig.for_raw_scans`).
    config : DetectConfig, optional
        How to search; the defaults if omitted.
    **overrides
        Fields of :class:`DetectConfig` that replace those of ``config``.

    Returns
    -------
    DetectedLandmarks
        The three points (subject's right eye first, as in
        :data:`~tprl.mesh.REFERENCE_LANDMARKS`), the nearest vertices and the
        fit's confidence.

    Raises
    ------
    TypeError
        If ``mesh`` is not a FaceMesh.
    LandmarkDetectionError
        If no face is found, or not reliably enough (see the module's
        *Checks*); the message names the mesh and the reason.

    Examples
    --------
    >>> from tprl.data.synthetic import synthetic_face
    >>> from tprl.data.artifacts import Artifacts
    >>> scan = synthetic_face(expression="SU", intensity=3, artifacts=Artifacts(rotation=150.0), seed=2)
    >>> found = detect(scan.mesh)
    >>> errors = np.linalg.norm(found.as_array() - scan.mesh.landmark_points(), axis=1)
    >>> bool(errors.max() < 5.0), found.confidence > 0.5
    (True, True)
    """
    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
    config = with_overrides(DetectConfig, config, overrides, what="landmark detection")
    pieces = _face_sized_components(mesh)
    if not pieces:
        return _Detection(mesh, config).run()
    if len(pieces) == 1:
        # one piece as large as a face, with the small ones near it (a cheek cut off by a hole); stray
        # fragments farther away (hair, a hand, a sensor's spikes hundreds of mm off) would mislead the fit
        result = _Detection(pieces[0], config).run()
        vertices = _onto_surface(result.as_array(), mesh.V, mesh.F)[1]
        return dataclasses.replace(result, vertices=vertices)
    # several pieces as large as a face: each is searched alone, and two faces are refused
    found, reasons = [], []
    for k, piece in enumerate(pieces):
        try:
            found.append((k, _Detection(piece, config).run()))
        except LandmarkDetectionError as error:
            reasons.append(str(error))
    # a second piece counts as a face only if found as surely as the first (a capture's shoulders fit
    # the template loosely), as for a second face on the same piece
    found.sort(key=lambda item: -item[1].confidence)
    found = found[:1] + [(k, f) for k, f in found[1:] if _sure(f, found[0][1], config)]
    if len(found) > 1:
        raise LandmarkDetectionError(
            f"{mesh.name}: it holds {len(found)} faces (separate pieces of surface around "
            + ", ".join(str(np.round(f.points['nose_tip'], 1).tolist()) for _, f in found)
            + "); crop the scan to one face")
    if not found:
        raise LandmarkDetectionError(reasons[0])
    k, result = found[0]
    # the points are on the piece; its vertices are renumbered in the whole mesh
    vertices = _onto_surface(result.as_array(), mesh.V, mesh.F)[1]
    return dataclasses.replace(result, vertices=vertices)


def with_detected_landmarks(mesh: FaceMesh, config: DetectConfig | None = None, *,
                            clean=None) -> tuple[FaceMesh, DetectedLandmarks]:
    """``mesh`` with its three reference points found by :func:`detect` on a cleaned copy.

    A raw scan's spikes and stray vertices would mislead the fit, so the
    points are searched on a copy cleaned by the cleaning steps of
    :func:`tprl.preprocess.preprocess` (no crop, no remeshing, every component
    kept: a second face beside the first is refused, not dropped), then
    attached to ``mesh`` itself, which the pipeline pre-processes as usual.

    Parameters
    ----------
    mesh : FaceMesh
        The scan; landmarks it already has are kept, the three reference
        points are replaced.
    config : DetectConfig, optional
    clean : PreprocessConfig, optional
        The cleaning; by default :meth:`~tprl.preprocess.PreprocessConfig.for_raw_scans`.
        Its crop, remeshing and component choice are switched off here.

    Returns
    -------
    mesh : FaceMesh
        In millimetres: a scan that holds no face in millimetres but one in
        metres or inches (:data:`UNITS`; its edges and area then those of a
        face scan) is converted, with a logged warning, and
        ``found.unit`` names the unit it came in.
    found : DetectedLandmarks

    Raises
    ------
    LandmarkDetectionError
        If no face is found (see :func:`detect`), in any unit; the message is
        the one for millimetres.
    PreprocessError
        If the cleaning leaves too little of the scan.
    """
    from tprl.preprocess import PreprocessConfig, PreprocessError, preprocess

    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
    clean = PreprocessConfig.for_raw_scans() if clean is None else clean
    if not isinstance(clean, PreprocessConfig):
        raise TypeError(f"clean must be a PreprocessConfig, got {type(clean).__name__}")
    clean = dataclasses.replace(clean, crop_radius=None, remesh=False, upsample=False, target_vertices=None,
                                target_edge_length=None, keep_component="all")
    failure = None
    for unit, scale in UNITS.items():
        # millimetres first; another unit only if the scan is no face in millimetres, and only where its
        # edges and area would then be those of a face scan
        if scale != 1.0 and (failure is None or not _plausible_in(mesh, scale)):
            continue
        scaled = FaceMesh(mesh.V * scale, mesh.F, {}, mesh.name)
        try:
            found = detect(preprocess(scaled, clean).mesh, config)
        except (LandmarkDetectionError, PreprocessError) as error:
            failure = failure or error
            continue
        if scale == 1.0:
            return mesh.with_landmarks(found.points), found
        logger.warning("%s: no face in millimetres, but a face in %s: converted to millimetres (x %g)",
                       mesh.name, unit, scale)
        marks = {name: np.asarray(p) * scale for name, p in mesh.landmarks.items()}
        converted = FaceMesh(mesh.V * scale, mesh.F, marks, mesh.name).with_landmarks(found.points)
        return converted, dataclasses.replace(found, unit=unit)
    raise failure


# -- the search ---------------------------------------------------------------------------


class _Detection:
    """One detection: the scan's samples and trees, the fits, the checks."""

    def __init__(self, mesh: FaceMesh, config: DetectConfig):
        self.mesh, self.config = mesh, config
        self.name = mesh.name
        used = np.unique(mesh.F)
        self.V, self.F = mesh.V, mesh.F
        area = _triangle_areas(self.V, self.F)
        self.area = float(area.sum())
        if len(used) < 50 or self.area <= 0:
            self._refuse(f"it has {len(used)} used vertices and {self.area:.3g} mm^2 of surface: too little for a face")
        rng = np.random.default_rng(config.seed)
        self.samples, self.sample_normals = _area_samples(self.V, self.F, area, config.samples, rng)
        # a denser sampling for the template-to-scan fits: about one point per mm^2, at most 60,000
        dense = int(np.clip(self.area, 2000, 60000))
        self.dense, _ = _area_samples(self.V, self.F, area, dense, rng)
        self.dense_tree = cKDTree(self.dense)

    def _refuse(self, why: str):
        raise LandmarkDetectionError(f"{self.name}: no face found: {why}")

    def run(self) -> DetectedLandmarks:
        c = self.config
        pose = self._face_fit(self._global_fit(self.samples, self.sample_normals))
        residual, coverage = self._fit_quality(pose)
        self._check_fit(pose, residual, coverage)
        points, refinement = self._refine(pose, coverage)
        confidence = self._confidence(residual, coverage)
        if max(refinement.values()) > c.max_refinement:
            worst = max(refinement, key=refinement.get)
            self._refuse(f"the local fit moved the {worst} {refinement[worst]:.1f} mm from the face fit, "
                         f"more than max_refinement={c.max_refinement:g} mm")
        if confidence < c.min_confidence:
            self._refuse(f"confidence {confidence:.2f} is below min_confidence={c.min_confidence:g} "
                         f"(template residual {residual:.2f} mm, coverage "
                         + ", ".join(f"{k} {v:.0%}" for k, v in coverage.items()) + ")")
        self._check_symmetry(pose, points)
        self._check_second_face(pose)
        snapped, vertices = _onto_surface(np.stack([points[n] for n in REFERENCE_LANDMARKS]), self.V, self.F)
        found = DetectedLandmarks(
            points={n: snapped[i] for i, n in enumerate(REFERENCE_LANDMARKS)},
            vertices=vertices, confidence=confidence, residual=residual, coverage=coverage,
            refinement=refinement, pose=pose,
        )
        logger.info("%s: landmarks detected, confidence %.2f, residual %.2f mm", self.name, confidence, residual)
        return found

    # -- 1. global fit: many starts, scan samples onto the coarse template ------------------

    def _global_fit(self, samples, normals) -> list:
        """Candidate template-to-scan poses, best first.

        Two searches from the same starts (eight "up" directions about each
        frontal candidate, the template's core centred at a few places about
        the scan's median point): scan samples onto the template (the face
        fills most of a cropped scan), and the template's core onto the scan
        (a whole capture's hair, neck and shoulders cannot pull it, since
        only the scan surface nearest the template counts).  Each search
        keeps its best few.
        """
        c = self.config
        coarse = _template(_COARSE_RESOLUTION)
        centre = np.median(samples, axis=0)
        core_centre = coarse.points[coarse.core].mean(axis=0)
        rotations = []
        for frontal in _frontal_candidates(samples, normals):
            reference = _perpendicular(frontal)
            for k in range(c.turns):
                angle = 2 * math.pi * k / c.turns
                up = math.cos(angle) * reference + math.sin(angle) * np.cross(frontal, reference)
                rotations.append(np.column_stack([np.cross(up, frontal), up, frontal]))  # template axes in the scan
        # scan onto template: the template's core centre on the scan's median point
        few = samples[:_START_SAMPLES]
        scored = []
        for R in rotations:
            start = _invert(Similarity(1.0, R, centre - R @ core_centre))
            inverse, cost = self._fit_to_template(few, start, coarse, iterations=8)
            scored.append((cost, inverse))
        scored.sort(key=lambda item: item[0])
        poses = []
        for _, inverse in scored[:3]:
            inverse, _ = self._fit_to_template(samples, inverse, coarse, iterations=c.iterations)
            poses.append(_invert(inverse))
        # template core onto the scan, rigidly, its nose tip (the origin) on each candidate nose tip
        core = coarse.points[coarse.core][::_CANDIDATE_STRIDE]
        rigid = []
        for R in rotations:
            for tip in self._nose_candidates(samples, R[:, 2]):
                pose = self._fit_to_scan(core, Similarity(1.0, R, tip), scale=False, iterations=6)
                rigid.append((self._capped_distance(pose.apply(core)), pose))
        rigid.sort(key=lambda item: item[0])
        return poses + [pose for _, pose in rigid[:_RIGID_KEPT]]

    def _nose_candidates(self, samples, frontal) -> np.ndarray:
        """Up to :data:`_NOSE_CANDIDATES` of ``samples`` that could be the nose tip, seen along ``frontal``.

        A nose tip is the highest point along the frontal direction within
        :data:`_NOSE_PEAK` mm, and stands out from the surface around it (the
        samples 20-40 mm away): the candidates are such local peaks, most
        prominent first.  Cached per direction (the eight turns about one
        frontal direction share it).
        """
        key = (id(samples), *np.round(frontal, 6))
        cache = self.__dict__.setdefault("_nose_cache", {})
        if key not in cache:
            P = samples
            height = P @ frontal
            tree = cKDTree(P)
            near = tree.query_ball_point(P, _NOSE_PEAK)
            ring = tree.query_ball_point(P, 40.0)
            peaks = []
            for i in range(len(P)):
                if height[i] < height[near[i]].max():
                    continue
                around = [j for j in ring[i] if np.linalg.norm(P[j] - P[i]) > 20.0]
                if len(around) < 10:
                    continue
                # surrounded: not a peak on the scan's border (a shoulder's edge, a fragment's rim)
                offset = P[around].mean(axis=0) - P[i]
                if np.linalg.norm(offset - (offset @ frontal) * frontal) > 12.0:
                    continue
                peaks.append((height[i] - float(np.median(height[around])), i))
            peaks.sort(reverse=True)
            cache[key] = P[[i for _, i in peaks[:_NOSE_CANDIDATES]]]
        return cache[key]

    def _capped_distance(self, points) -> float:
        """RMS distance of ``points`` to the scan, each capped at :attr:`DetectConfig.near`.

        Unlike a trimmed RMS, a pose cannot leave a part of the template off
        the scan for free: every point off the surface counts the cap, so
        only poses covering the template alike compete (a hole at the eyes
        costs every pose near the right one the same).
        """
        d = np.minimum(self.dense_tree.query(points)[0], self.config.near)
        return float(np.sqrt(np.mean(d**2)))

    def _face_fit(self, starts) -> Similarity:
        """The fine template's core fitted from each start; the fit that ends closest to the scan."""
        fine = _template(_FINE_RESOLUTION)
        core = fine.points[fine.core]
        few = core[::_CANDIDATE_STRIDE]  # the candidates are told apart on every few points
        fits = [self._fit_to_scan(few, start, scale=True, iterations=8) for start in starts]
        # told apart on the core and on the whole face (mouth and chin too) together: on a whole
        # capture a fit on the neck can match the core alone, not the whole face; with the mouth
        # open, a template upside down on the nose can match the whole face alone, not the core
        face = fine.points[np.linalg.norm(fine.points, axis=1) < _SELECTION_RADIUS][::_CANDIDATE_STRIDE]
        best = min(fits, key=lambda pose: self._capped_distance(pose.apply(face))
                   + self._capped_distance(pose.apply(few)))
        return self._fit_to_scan(core, best, scale=True)

    def _fit_to_template(self, samples, inverse: Similarity, template: _Template, *, iterations: int):
        """Trimmed similarity ICP of scan samples onto the template; ``inverse`` maps scan to template."""
        c = self.config
        keep = max(3, int(c.trim * len(samples)))
        cost = math.inf
        for _ in range(iterations):
            moved = inverse.apply(samples)
            d, index = template.tree.query(moved)
            order = np.argpartition(d, keep - 1)[:keep]
            cost = float(np.sqrt(np.mean(d[order] ** 2)))
            inverse = _similarity(samples[order], template.points[index[order]],
                                  1.0 / c.max_scale, 1.0 / c.min_scale)
        return inverse, cost

    # -- 2. template core onto the scan -----------------------------------------------------

    def _fit_to_scan(self, points, pose: Similarity, *, scale: bool, weights=None, iterations: int | None = None,
                     bounds=None) -> Similarity:
        """Trimmed ICP of template ``points`` onto the scan's dense samples; ``pose`` maps template to scan.

        With ``scale``, the three scales are fitted too, within ``bounds``
        (relative to ``pose``'s) or the configured range.  ``weights`` (one
        per point) say how much each point counts.
        """
        c = self.config
        if bounds is None:
            lo, hi = _scale_range(c)
        else:
            lo, hi = pose.scale * bounds[0], pose.scale * bounds[1]
        w = np.ones(len(points)) if weights is None else weights
        n = iterations or c.iterations
        for k in range(n):
            d, index = self.dense_tree.query(pose.apply(points))
            if c.robust_scale is None:
                robust = w
            else:
                # Geman-McClure weights, their scale shrinking from 4x to 1x: first converge, then
                # stop listening to the pairs far apart (holes, expressions)
                sigma2 = (c.robust_scale * (1.0 + 3.0 * (1.0 - k / max(n - 1, 1)))) ** 2
                robust = w * sigma2 / (sigma2 + d**2)
            Q = self.dense[index]
            if scale:
                pose = _anisotropic(points, Q, robust, pose, lo, hi)
            else:
                R, t = kabsch(points * pose.scale, Q, weights=robust)
                pose = Similarity(pose.scale, R, t)
        return pose

    def _core_residual(self, pose: Similarity, template: _Template):
        d = self.dense_tree.query(pose.apply(template.points[template.core]))[0]
        keep = max(3, int(self.config.trim * len(d)))
        return float(np.sqrt(np.mean(np.partition(d, keep - 1)[:keep] ** 2))), d

    def _fit_quality(self, pose: Similarity):
        """Trimmed RMS of the fine core, and the covered fraction of each region."""
        fine = _template(_FINE_RESOLUTION)
        residual, _ = self._core_residual(pose, fine)
        d = self.dense_tree.query(pose.apply(fine.points))[0]
        covered = d <= self.config.near
        regions = {"core": fine.core}
        for key, name in (("nose", "nose_tip"), ("right_eye", "right_eye_outer"), ("left_eye", "left_eye_outer")):
            regions[key] = np.linalg.norm(fine.points - fine.landmarks[name], axis=1) < _REGION_RADIUS
        coverage = {key: float(covered[mask].mean()) for key, mask in regions.items()}
        return residual, coverage

    def _check_fit(self, pose: Similarity, residual: float, coverage: dict):
        c = self.config
        scale = np.broadcast_to(pose.scale, 3)
        lo, hi = _scale_range(c)
        # the width says whether this is a face in millimetres; the height varies with the expression
        # and the depth more (and a frontal range scan loses the steep sides), so they may rest on
        # their bounds
        if not lo[0] * 1.001 < scale[0] < hi[0] * 0.999:
            self._refuse(f"the face template fits only at scales {np.round(scale, 3).tolist()} (width, "
                         f"height, depth), at the edge of their ranges {np.round(lo, 2).tolist()} to "
                         f"{np.round(hi, 2).tolist()}: is the mesh a face, in millimetres?")
        if residual > c.max_residual:
            self._refuse(f"the face template's eyes, nose and forehead lie {residual:.2f} mm (trimmed RMS) "
                         f"from the surface at best, more than max_residual={c.max_residual:g} mm")
        for key, value in coverage.items():
            # a stereo scan's eye is often a hole (dark, moving): its corner then comes from the face fit,
            # and only an eye region with next to no surface (cut off) is refused
            if value < (_MIN_EYE_COVERAGE if key.endswith("_eye") else c.min_coverage):
                what = {"core": "the upper face", "nose": "the nose", "right_eye": "the right eye corner",
                        "left_eye": "the left eye corner"}[key]
                self._refuse(f"the scan covers only {value:.0%} of {what} of the fitted face template "
                             f"(min_coverage={c.min_coverage:g}): is it cut off, or is this not a face?")

    def _confidence(self, residual: float, coverage: dict) -> float:
        c = self.config
        fit = np.clip((c.max_residual - residual) / max(c.max_residual - 1.0, 1e-9), 0.0, 1.0)
        least = min(coverage["core"], coverage["nose"])
        cover = np.clip((least - c.min_coverage) / max(0.8 - c.min_coverage, 1e-9), 0.0, 1.0)
        return float(min(fit, cover))

    # -- 3. local refinement ------------------------------------------------------------------

    def _refine(self, pose: Similarity, coverage: dict):
        """Each point from a local fit of its patch; an eye mostly missing (a hole) keeps the face fit's corner."""
        c = self.config
        fine = _template(_FINE_RESOLUTION)
        points, refinement = {}, {}
        region = {"right_eye_outer": "right_eye", "left_eye_outer": "left_eye", "nose_tip": "nose"}
        for name in REFERENCE_LANDMARKS:
            mark = fine.landmarks[name]
            if coverage[region[name]] < _REFINE_COVERAGE:
                points[name], refinement[name] = pose.apply(mark), 0.0
                continue
            centre = _PATCH_CENTRES[name](fine.landmarks)
            patch = fine.points[np.linalg.norm(fine.points - centre, axis=1) < c.patch_radius]
            local = self._fit_to_scan(patch, pose, scale=name != "nose_tip", iterations=15, bounds=_PATCH_SCALE)
            if name == "nose_tip":
                point = self._most_prominent(local.apply(mark), local.frontal)
            else:
                point = local.apply(mark)
            points[name] = point
            refinement[name] = float(np.linalg.norm(point - pose.apply(mark)))
        return points, refinement

    def _most_prominent(self, centre, frontal):
        """The scan point farthest along ``frontal`` near ``centre``, heights Gaussian-smoothed."""
        c = self.config
        inside = self.dense_tree.query_ball_point(centre, c.tip_radius)
        if not inside:
            self._refuse(f"no surface lies within {c.tip_radius:g} mm of where the nose tip should be")
        P = self.dense[inside]
        height = P @ frontal
        if c.tip_smoothing > 0:
            d2 = ((P[:, None, :] - P[None, :, :]) ** 2).sum(axis=2)
            w = np.exp(-d2 / (2 * c.tip_smoothing**2))
            height = (w @ height) / w.sum(axis=1)
        return P[int(np.argmax(height))]

    def _check_symmetry(self, pose: Similarity, points: dict):
        """Refuse eye corners that are not roughly mirror images of each other about the face's midplane."""
        right, left = pose.inverse_apply(np.stack([points["right_eye_outer"], points["left_eye_outer"]]))
        mirrored = right * np.array([-1.0, 1.0, 1.0])
        gap = float(np.linalg.norm(mirrored - left) * pose.mean_scale)
        if gap > self.config.max_asymmetry:
            self._refuse(f"the eye corners found are {gap:.1f} mm from mirror images of each other about the "
                         f"face's midplane, more than max_asymmetry={self.config.max_asymmetry:g} mm")

    # -- 4. a second face --------------------------------------------------------------------

    def _check_second_face(self, pose: Similarity):
        """Refuse a scan with another face beside the one found."""
        coarse = _template(_COARSE_RESOLUTION)
        footprint = cKDTree(pose.apply(coarse.points))
        far = footprint.query(self.dense)[0] > 20.0
        template_area = _TEMPLATE_AREA * pose.mean_scale**2
        if far.sum() < 0.4 * template_area:  # the dense samples are about one per mm^2
            return
        rest = self.dense[far]
        take = np.random.default_rng(self.config.seed + 1).choice(len(rest), size=min(len(rest), self.config.samples),
                                                                  replace=False)
        other = _Detection.__new__(_Detection)
        other.mesh, other.config, other.name = self.mesh, self.config, self.name
        other.dense, other.dense_tree = rest, cKDTree(rest)
        normals = np.zeros((len(take), 3))
        try:
            second = other._face_fit(other._global_fit(rest[take], normals)[:1])
            residual, coverage = other._fit_quality(second)
        except LandmarkDetectionError:
            return
        # as sure of the second face as a detection must be of the first: a whole capture's neck,
        # shoulders or hair fit the template loosely somewhere
        if self._confidence(residual, coverage) >= self.config.min_confidence and min(coverage.values()) >= 0.8:
            where = np.round(second.apply(np.zeros(3)), 1).tolist()
            self._refuse(f"it holds two faces (a second nose tip near {where}); crop the scan to one face")


#: Area (mm^2) of the built-in average face (the template at scale 1), measured once.
_TEMPLATE_AREA = 32800.0
#: The ranges of the width, height and depth scales, relative to min_scale and max_scale: a face's
#: depth varies most between faces, and raised brows or an open mouth stretch its height.
_SPREAD = np.array([[1.0, 0.95, 0.85], [1.0, 1.12, 1.2]])
#: Every how many core points fit the candidate poses before the best is refined on all.
_CANDIDATE_STRIDE = 3
#: Scan samples that score each start of the global fit.
_START_SAMPLES = 400
#: A small piece of surface this close (mm) to a face-sized one is part of the face (cut off by a hole).
_NEAR_PIECE = 10.0
#: Candidate nose tips tried per frontal direction, and the radius (mm) within which a nose tip is the
#: highest point along it.
_NOSE_CANDIDATES = 6
_NOSE_PEAK = 15.0
#: Radius (mm, about the nose tip) of the template that tells the candidate face fits apart.
_SELECTION_RADIUS = 85.0
#: How many of the rigid starts' best poses go on to the face fit.
_RIGID_KEPT = 4


# -- small array helpers ------------------------------------------------------------------


def _face_sized_components(mesh: FaceMesh) -> list:
    """The pieces of ``mesh`` with at least a third of a face's area, largest first, each with the small
    pieces near it (within :data:`_NEAR_PIECE` mm: a part of the face cut off by a hole); none if no
    piece is that large."""
    n, labels = connected_components(mesh.F, mesh.n_vertices)
    if n == 1:
        return [mesh]
    face_label = labels[mesh.F[:, 0]]
    area = np.bincount(face_label, weights=_triangle_areas(mesh.V, mesh.F), minlength=n)
    big = [k for k in np.argsort(-area) if area[k] >= _TEMPLATE_AREA / 3]
    if not big:
        return []
    small = [k for k in range(n) if area[k] > 0 and k not in big]
    pieces = []
    for k in big:
        tree = cKDTree(mesh.V[labels == k])
        keep = {k} | {j for j in small if tree.query(mesh.V[labels == j], distance_upper_bound=_NEAR_PIECE)[0].min()
                      < _NEAR_PIECE}
        pieces.append(FaceMesh(mesh.V, mesh.F[np.isin(face_label, list(keep))], {}, mesh.name).remove_unreferenced())
    return pieces



def _sure(other: DetectedLandmarks, best: DetectedLandmarks, config: DetectConfig) -> bool:
    """Whether a second detection is as sure a face as the best one: a confidence near the best's, every
    region covered."""
    return other.confidence >= max(config.min_confidence, 0.8 * best.confidence) and min(other.coverage.values()) >= 0.8


def _plausible_in(mesh: FaceMesh, scale: float) -> bool:
    """Whether ``mesh`` times ``scale`` has a face scan's median edge (0.05-15 mm) and area (4,000-10^6 mm^2)."""
    edges = np.linalg.norm(mesh.V[mesh.F] - mesh.V[np.roll(mesh.F, 1, axis=1)], axis=2)
    area = float(_triangle_areas(mesh.V, mesh.F).sum())
    return 0.05 <= float(np.median(edges)) * scale <= 15.0 and 4e3 <= area * scale**2 <= 1e6


def _triangle_areas(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def _area_samples(V, F, area, count, rng):
    """``count`` points uniform by area on ``(V, F)``, with their triangles' unit normals."""
    face = rng.choice(len(F), size=count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = V[F[face, 0]], V[F[face, 1]], V[F[face, 2]]
    points = a + u[:, None] * (b - a) + v[:, None] * (c - a)
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.ascontiguousarray(points), n


def _frontal_candidates(samples, normals):
    """Unit directions that may be the face's front.

    The least-variance principal axis of the samples is the face's depth
    direction (a face is wider and taller than it is deep).  Its sign is the
    one of the area-weighted mean normal when the surface is consistently
    oriented (a face's normals point to the front); both signs otherwise, and
    the mean normal itself when it is far from the axis.
    """
    centred = samples - samples.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][2]
    mean_normal = normals.mean(axis=0)
    length = np.linalg.norm(mean_normal)
    if length < 0.3:  # normals not consistently oriented, or a closed surface
        return [axis, -axis]
    m = mean_normal / length
    if abs(m @ axis) > 0.8:
        return [axis if m @ axis > 0 else -axis]
    return [axis, -axis, m]


def _perpendicular(direction):
    """A unit vector perpendicular to ``direction``."""
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    p = np.cross(direction, helper)
    return p / np.linalg.norm(p)


def _similarity(P, Q, min_scale, max_scale) -> Similarity:
    """The similarity ``x -> s R x + t`` that best maps ``P`` onto ``Q`` (Umeyama), ``s`` clipped."""
    R, _ = kabsch(P, Q)
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    Pc, Qc = P - cp, Q - cq
    s = float(np.sum(Qc * (Pc @ R.T)) / max(np.sum(Pc**2), 1e-300))
    s = float(np.clip(s, min_scale, max_scale))
    return Similarity(s, R, cq - s * (R @ cp))


def _scale_range(config: DetectConfig):
    """Bounds (3,) of the template's width, height and depth scales (:data:`_SPREAD`)."""
    return config.min_scale * _SPREAD[0], config.max_scale * _SPREAD[1]


def _invert(pose: Similarity) -> Similarity:
    """The inverse of a similarity with one scale."""
    s = float(pose.scale)
    return Similarity(1.0 / s, pose.R.T, -(pose.R.T @ pose.t) / s)


def _anisotropic(P, Q, w, pose: Similarity, min_scale, max_scale) -> Similarity:
    """One alternation of the weighted fit of ``x -> R (S x) + t`` from ``P`` onto ``Q``: rotation, then scales.

    With ``R`` fixed, each scale is a one-variable weighted least-squares fit
    along its template axis: ``S_k = cov_w(P_k, (R^T Q)_k) / var_w(P_k)``.
    """
    S = np.broadcast_to(pose.scale, 3).astype(np.float64)
    R, _ = kabsch(P * S, Q, weights=w)
    w = w / w.sum()
    Pc = P - w @ P
    Z = Q @ R
    Zc = Z - w @ Z
    S = np.clip((w @ (Pc * Zc)) / np.maximum(w @ (Pc**2), 1e-300), min_scale, max_scale)
    t = w @ Q - R @ (S * (w @ P))
    return Similarity(S, R, t)


def _onto_surface(P, V, F):
    """Each point moved to its closest surface point, and the vertex nearest to that."""
    import igl

    _, faces, closest = igl.point_mesh_squared_distance(P, V, F)
    corners = F[faces]
    d2 = ((V[corners] - closest[:, None, :]) ** 2).sum(axis=2)
    vertices = corners[np.arange(len(P)), d2.argmin(axis=1)].astype(np.int64)
    return np.ascontiguousarray(closest), vertices
