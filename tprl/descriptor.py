"""3PRL points: where the level curves cross the radial curves (the paper's Section 5).

:func:`describe` runs the representation stages on one face mesh with its
reference points and returns a :class:`Descriptor`: the points indexed by
(level k, angle j), with a mask for the pairs that do not exist on the mesh.

Representations (``DescriptorConfig.representation``), all with the same output type:

``"3prl"``
    The paper's: the intersections of the level curves of the summed
    potential with the radial curves.  With the three reference points this is
    the three-polar representation; with ``reference=("nose_tip",)`` it is the
    *unipolar* baseline (levels of the nose-tip potential, radial curves
    around its minimum).
``"levels"``
    Level curves alone: each level curve sampled at M points evenly spaced by
    arc length, starting where it crosses the reference half-plane.
``"radial"``
    Radial curves alone: each radial curve sampled at K points evenly spaced
    by arc length, out to the median arc length at which the radial curves
    reach the last level.

Extraction (``DescriptorConfig.extract``):

``"exact"``
    Level curves and radial curves of the piecewise-linear mesh functions.
    Each 3PRL point is the *first* crossing of level k along radial curve j,
    walking out from C_e: it lies exactly on the half-plane, and the
    interpolated potential there equals ``lambda_k``.
``"band"``
    The paper's approximation: the centroid of the vertices that are both in
    the level band ``|U3 - lambda_k| <= eps`` and in the radial band (within
    ``eps_p`` of the half-plane, on the ray's side).
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import igl
import numpy as np

from . import __version__
from .config import with_overrides
from .config.descriptor import EXTRACTIONS, REPRESENTATIONS, DescriptorConfig
from .errors import LandmarkError, TprlError, UnreachableVerticesError
from .geodesics import GeodesicSolver
from .levels import LevelValues, level_band, level_curves, level_values, three_polar_potential
from .mesh import REFERENCE_LANDMARKS, FaceMesh, boundary_edges, mean_edge_length
from .radial import (RadialCurves, RadialFrame, level_zero_center, radial_band, radial_curves, radial_frame,
                     surface_normal)

__all__ = [
    "REPRESENTATIONS",
    "EXTRACTIONS",
    "DescriptorConfig",
    "Descriptor",
    "DescriptionStages",
    "describe",
    "describe_stages",
    "descriptor_from_stages",
    "check_reference_points_apart",
    "landmark_solver",
    "reference_potentials",
    "solver_landmarks",
    "load_descriptor",
    "CURVE_ARRAYS",
    "SYNTHESIZED_ARRAYS",
    "synthesized_fraction",
]

#: Reference points closer than this many mean edge lengths coincide: the mesh cannot tell them apart
#: (one vertex given twice, the same coordinates twice, or two points a rounding error apart).  Half an
#: edge, so that the points given and those the pre-processing moved to their nearest vertices obey one
#: rule; a face's reference points are tens of edges apart.
COINCIDE_EDGES = 0.5

#: Default band half-widths, in units of the mean edge length h.
EPS_LEVEL_EDGES = 2.0
EPS_PLANE_EDGES = 1.0


@dataclass(frozen=True, eq=False)
class Descriptor:
    """A face described by points indexed by (level k, angle j).

    Attributes
    ----------
    points : (K, M, 3) float64
        ``points[k, j]`` is the point of level ``k + 1`` on radial curve ``j``;
        NaN where ``mask`` is False.
    mask : (K, M) bool
        Which points exist (a radial curve can leave the mesh before a level).
    level_values : (K,) float64
        ``lambda_1 .. lambda_K``.
    angles : (M,) float64
        ``2 pi j / M``.
    center : (3,) float64
        C_e.
    frame : (3, 3) float64
        Rows: the up direction (angle 0), the side direction (angle pi/2), the axis.
    reference_points : (3, 3) float64
        Right eye outer corner, left eye outer corner, nose tip.
    config : DescriptorConfig
    version : str
        The tprl version that made it.
    meta : dict
        Anything else worth keeping (mesh name, timings, the potential's minimum).
    radial_curves : (M, T, 3) float64, optional
        Radial curve ``j`` resampled at T points evenly spaced by arc length, from
        C_e to where it first reaches the last level ``lambda_K``.  A curve that
        leaves the mesh before that level is sampled over the median length of
        the curves that reach it, and its samples past the mesh are NaN.
        Present for the ``"3prl"`` representation (None for the baselines and
        for descriptors saved before tprl kept curves).
    radial_mask : (M, T) bool, optional
        Which samples of ``radial_curves`` exist.
    level_curves : (K, T, 3) float64, optional
        Level curve ``k`` (the longest piece of level ``k + 1``) resampled as a
        closed curve at T points evenly spaced by arc length, without repeating
        the first, starting where it is nearest the reference half-plane and
        turning towards increasing angle; NaN where the level is not closed on
        the mesh (it runs into the boundary).
    level_closed : (K,) bool, optional
        Which levels are closed curves.
    radial_synthesized : (M,) float64, optional
        The fraction of each radial curve's samples that lie on surface the
        pre-processing synthesized (filled holes: ``FaceMesh.synthesized``),
        0 on a scan without; kept with the curves (None for descriptors saved
        before tprl measured it, read as 0).  The curve quality filter
        (:func:`tprl.matching.curve_quality`) leaves out the curves that lie
        mostly on it.
    level_synthesized : (K,) float64, optional
        The same for each closed level curve (0 for a level that is not closed).
    """

    points: np.ndarray
    mask: np.ndarray
    level_values: np.ndarray
    angles: np.ndarray
    center: np.ndarray
    frame: np.ndarray
    reference_points: np.ndarray
    config: DescriptorConfig
    version: str = __version__
    meta: dict = field(default_factory=dict)
    radial_curves: np.ndarray | None = None
    radial_mask: np.ndarray | None = None
    level_curves: np.ndarray | None = None
    level_closed: np.ndarray | None = None
    radial_synthesized: np.ndarray | None = None
    level_synthesized: np.ndarray | None = None

    @property
    def has_curves(self) -> bool:
        """Whether the whole curves are kept (the input of the elastic matchers)."""
        return self.radial_curves is not None

    def curve_arrays(self) -> dict:
        """The curve arrays by name (empty when the descriptor has none)."""
        if not self.has_curves:
            return {}
        arrays = {name: getattr(self, name) for name in CURVE_ARRAYS}
        arrays.update({name: getattr(self, name) for name in SYNTHESIZED_ARRAYS if getattr(self, name) is not None})
        return arrays

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape

    @property
    def n_found(self) -> int:
        return int(self.mask.sum())

    @property
    def n_missing(self) -> int:
        return int(self.mask.size - self.mask.sum())

    def points_valid(self) -> np.ndarray:
        """The points that exist, as an (n, 3) array in (k, j) order."""
        return self.points[self.mask]

    def save(self, path) -> None:
        """Write to a ``.npz`` file (no pickle; metadata as JSON), atomically."""
        from .io import atomic_write

        meta = {"config": self.config.to_dict(), "version": self.version, "meta": self.meta}
        with atomic_write(path) as handle:
            np.savez(
                handle, points=self.points, mask=self.mask, level_values=self.level_values,
                angles=self.angles, center=self.center, frame=self.frame,
                reference_points=self.reference_points, metadata=np.array(json.dumps(meta)),
                **self.curve_arrays(),
            )


_ARRAYS = ("points", "mask", "level_values", "angles", "center", "frame", "reference_points")
#: The optional arrays of a descriptor that keeps its curves (all or none of them).
CURVE_ARRAYS = ("radial_curves", "radial_mask", "level_curves", "level_closed")
#: The curves' fractions on synthesized surface: optional beside the curves (older descriptors lack them).
SYNTHESIZED_ARRAYS = ("radial_synthesized", "level_synthesized")


def check_curve_arrays(arrays: dict, shape: tuple) -> str | None:
    """What is wrong with a descriptor's curve arrays for a (K, M) mask, or None (all four or none)."""
    present = [k for k in CURVE_ARRAYS if arrays.get(k) is not None]
    if not present:
        return None
    if len(present) != len(CURVE_ARRAYS):
        missing = next(k for k in CURVE_ARRAYS if k not in present)
        return f"curve arrays without {missing!r}"
    K, M = shape
    T = arrays["radial_curves"].shape[1] if arrays["radial_curves"].ndim == 3 else -1
    expected = {"radial_curves": (M, T, 3), "radial_mask": (M, T), "level_curves": (K, T, 3), "level_closed": (K,)}
    for name, want in expected.items():
        if arrays[name].shape != want:
            return f"{name} has shape {arrays[name].shape}, expected {want} for {K} levels and {M} radial curves"
    for name in ("radial_mask", "level_closed"):
        if arrays[name].dtype != bool:
            return f"{name} must be boolean, got {arrays[name].dtype}"
    for name, want in (("radial_synthesized", (M,)), ("level_synthesized", (K,))):
        value = arrays.get(name)
        if value is not None and (value.shape != want or value.dtype != np.float64):
            return f"{name} has shape {value.shape} ({value.dtype}), expected {want} float64"
    return None


def load_descriptor(path) -> Descriptor:
    """Read a :class:`Descriptor` written by :meth:`Descriptor.save`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in (*_ARRAYS, "metadata") if k not in data]
            if missing:
                raise TprlError(f"{path}: not a tprl descriptor (no {missing[0]!r} array)")
            arrays = {k: data[k] for k in _ARRAYS}
            arrays.update({k: data[k] for k in (*CURVE_ARRAYS, *SYNTHESIZED_ARRAYS) if k in data})
            meta = json.loads(str(data["metadata"]))
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        if isinstance(exc, TprlError) or isinstance(exc, FileNotFoundError):
            raise
        raise TprlError(f"{path}: cannot read a descriptor ({exc})") from exc
    K, M = arrays["mask"].shape
    if arrays["points"].shape != (K, M, 3):
        raise TprlError(f"{path}: points have shape {arrays['points'].shape}, mask {arrays['mask'].shape}")
    problem = check_curve_arrays(arrays, (K, M))
    if problem:
        raise TprlError(f"{path}: not a valid tprl descriptor ({problem})")
    return Descriptor(config=DescriptorConfig.from_dict(meta["config"]), version=meta["version"],
                      meta=meta.get("meta", {}), **arrays)


@dataclass(frozen=True, eq=False)
class DescriptionStages:
    """Everything :func:`describe` computes on the way, for figures and notebooks.

    Attributes
    ----------
    mesh : FaceMesh
    potentials : (r, n) float64
        One geodesic potential per reference landmark.
    potential : (n,) float64
        Their sum (U3 for the paper's three points).
    levels : LevelValues
    frame : RadialFrame
    center_face : int
        The triangle holding C_e.
    angles : (M,) float64
    edge_length : float
        The mean edge length h of the mesh.
    eps, eps_p : float
        The band half-widths used.
    config : DescriptorConfig
    seconds : dict
        Time spent in each stage.
    """

    mesh: FaceMesh
    potentials: np.ndarray
    potential: np.ndarray
    levels: LevelValues
    frame: RadialFrame
    center_face: int
    angles: np.ndarray
    edge_length: float
    eps: float
    eps_p: float
    config: DescriptorConfig
    seconds: dict

    @functools.cached_property
    def radial(self) -> RadialCurves:
        """The exact radial curves (computed on first use: the band extraction needs them only for figures)."""
        start = time.perf_counter()
        curves = radial_curves(self.mesh.V, self.mesh.F, self.potential, self.frame, self.angles, self.center_face)
        self.seconds["radial_curves"] = time.perf_counter() - start
        return curves

    def level_curves(self):
        """The exact level curves as polylines, a list per level (see :func:`tprl.levels.level_curves`)."""
        return level_curves(self.mesh.V, self.mesh.F, self.potential, self.levels.values)


def check_reference_points_apart(points, edge_length: float, *, source: str) -> None:
    """Refuse reference points that coincide: closer than :data:`COINCIDE_EDGES` mean edge lengths.

    Parameters
    ----------
    points : mapping of str to (3,) float64
        The reference points by name.
    edge_length : float
        The mean edge length of their mesh.
    source : str
        Where the points come from (a landmark file, a mesh), the start of the message.

    Raises
    ------
    LandmarkError
        Naming the two points, where they are and how far apart.

    Examples
    --------
    >>> marks = {"right_eye_outer": [0.0, 0, 0], "left_eye_outer": [0.0, 0, 0.1], "nose_tip": [40.0, 0, 0]}
    >>> try:
    ...     check_reference_points_apart(marks, 2.0, source="face.txt")
    ... except LandmarkError as error:
    ...     print(error)  # doctest: +ELLIPSIS
    face.txt: the reference points right_eye_outer and left_eye_outer coincide (0.1 apart, at [0.0, 0.0, 0.0] ...
    """
    names = list(points)
    P = np.array([np.asarray(points[n], dtype=np.float64).reshape(3) for n in names])
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            gap = float(np.linalg.norm(P[i] - P[j]))
            if gap <= COINCIDE_EDGES * edge_length:
                where = (f"both at {np.round(P[i], 3).tolist()}" if gap == 0.0 else
                         f"{gap:.3g} apart, at {np.round(P[i], 3).tolist()} and {np.round(P[j], 3).tolist()}")
                raise LandmarkError(f"{source}: the reference points {names[i]} and {names[j]} coincide ({where}; "
                                    f"closer than {COINCIDE_EDGES:g} x the mean edge length {edge_length:.3g}): check "
                                    "the landmark file")


def solver_landmarks(config: DescriptorConfig) -> tuple[str, ...]:
    """The landmarks a description with ``config`` inserts into the mesh before its geodesics.

    The three reference points of the radial frame, then those of
    ``config.reference``: so the unipolar baseline (the nose tip alone) and
    the three-polar representation of a face measure on the same refined mesh
    and can share one solver (:func:`landmark_solver`).

    Examples
    --------
    >>> solver_landmarks(DescriptorConfig(reference=("nose_tip",)))
    ('right_eye_outer', 'left_eye_outer', 'nose_tip')
    """
    return tuple(dict.fromkeys([*REFERENCE_LANDMARKS, *config.reference]))


def landmark_solver(mesh: FaceMesh, config: DescriptorConfig | None = None, *, landmarks=None,
                    **overrides) -> GeodesicSolver:
    """The geodesic solver of a face, its landmarks inserted once, for every description of it.

    Parameters
    ----------
    mesh : FaceMesh
    config : DescriptorConfig, optional
        Its ``geodesic`` and ``heat_time_factor`` make the solver.
    landmarks : sequence of str, optional
        The landmarks to insert; default :func:`solver_landmarks` of ``config``.
        Give the union of those of several configs to describe a face several
        ways (three-polar, unipolar) on one set-up.
    **overrides
        Fields of :class:`DescriptorConfig`.

    Returns
    -------
    GeodesicSolver
        Pass it to :func:`describe` (``solver=``) with any config of the same
        geodesic method whose landmarks it holds.
    """
    config = with_overrides(DescriptorConfig, config, overrides, what="descriptor")
    names = solver_landmarks(config) if landmarks is None else tuple(landmarks)
    return GeodesicSolver(mesh.V, mesh.F, method=config.geodesic, heat_time_factor=config.heat_time_factor,
                          points=mesh.landmark_points(names), name=mesh.name)


def reference_potentials(solver: GeodesicSolver, mesh: FaceMesh, names) -> np.ndarray:
    """The geodesic potentials of the landmarks ``names`` of ``mesh`` (its solver ``solver``), one row each.

    Parameters
    ----------
    solver : GeodesicSolver
        The face's solver (:func:`landmark_solver`).
    mesh : FaceMesh
    names : sequence of str
        Landmarks of ``mesh``, e.g. a config's ``reference``.

    Returns
    -------
    U : (len(names), n) float64

    Raises
    ------
    LandmarkError
        If the landmarks lie on different connected components of the surface
        (the message says which lies where).
    UnreachableVerticesError
        If the surface has components that none of them lies on (stray pieces
        the pre-processing would have removed).
    """
    names = list(names)
    U = solver.distances(mesh.landmark_points(names), on_unreachable="inf")
    reached = np.isfinite(U)
    if reached.all():
        return U
    pieces = {}  # the vertices a landmark reaches (its component) -> the landmarks on it
    for name, row in zip(names, reached):
        pieces.setdefault(row.tobytes(), []).append(name)
    if len(pieces) > 1:
        sizes = {key: int(np.frombuffer(key, dtype=bool).sum()) for key in pieces}
        where = ", ".join(f"{' and '.join(on)} on one of {sizes[key]} vertices" for key, on in pieces.items())
        raise LandmarkError(f"{mesh.name}: the landmarks lie on different connected components of the surface "
                            f"({where}): they must all lie on the face; check the landmarks")
    missing = np.flatnonzero(~reached[0])
    raise UnreachableVerticesError(
        f"{mesh.name}: {missing.size} of {mesh.n_vertices} vertices lie in connected components apart from the "
        f"one of the landmarks {', '.join(names)} (e.g. vertex {int(missing[0])}): no geodesic reaches them",
        missing, advice="keep only the face's component first (tprl.preprocess with keep_component='landmarks')")


def describe_stages(mesh: FaceMesh, config: DescriptorConfig | None = None, *, potentials=None,
                    solver: GeodesicSolver | None = None, **overrides) -> DescriptionStages:
    """Run the representation stages up to the radial curves (see :func:`describe`).

    ``potentials`` (r, n), if given, are the geodesic potentials of the
    landmarks in ``config.reference`` (in that order), computed beforehand with
    ``config.geodesic``; they are used instead of computing them again (an
    ablation over K and M reuses them).  Otherwise they come from ``solver``
    (see :func:`landmark_solver`), by default a new one that inserts
    :func:`solver_landmarks` of ``config``.
    """
    config = with_overrides(DescriptorConfig, config, overrides, what="descriptor")
    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
    if potentials is not None and solver is not None:
        raise ValueError("give potentials or a solver, not both")
    needed = list(solver_landmarks(config))
    missing = [n for n in needed if n not in mesh.landmarks]
    if missing:
        have = ", ".join(sorted(mesh.landmarks)) or "none"
        raise TprlError(f"{mesh.name}: no landmark {missing[0]!r} (has: {have}); describe needs {', '.join(needed)}")
    V, F = mesh.V, mesh.F
    h = mean_edge_length(V, F)
    check_reference_points_apart({n: mesh.landmarks[n] for n in needed}, h, source=mesh.name)
    eps = config.eps if config.eps is not None else EPS_LEVEL_EDGES * h
    eps_p = config.eps_p if config.eps_p is not None else EPS_PLANE_EDGES * h
    seconds = {}

    start = time.perf_counter()
    if potentials is None:
        if solver is None:
            solver = landmark_solver(mesh, config)
        else:
            _check_solver(solver, mesh, config)
        U = reference_potentials(solver, mesh, config.reference)
    else:
        U = np.asarray(potentials, dtype=np.float64)
        if U.shape != (len(config.reference), mesh.n_vertices):
            raise ValueError(f"potentials must have shape {(len(config.reference), mesh.n_vertices)} "
                             f"(one row per reference landmark), got {U.shape}")
    seconds["geodesics"] = time.perf_counter() - start

    start = time.perf_counter()
    potential = three_polar_potential(U)
    border = np.unique(boundary_edges(F))
    try:
        levels = level_values(potential, F, levels=config.levels, alpha=config.alpha, boundary_vertices=border)
        center, face, _ = level_zero_center(V, F, potential, eps, boundary_vertices=border)
    except TprlError as exc:  # these name no mesh: say which face it was
        raise TprlError(f"{mesh.name}: {exc}") from None
    references = mesh.landmark_points(REFERENCE_LANDMARKS)
    up_from = references[2] if config.up == "nose" else None
    frame = radial_frame(center, references, up_from=up_from, name=f"{mesh.name}: reference points")
    if config.axis == "surface":
        axis = surface_normal(V, center, frame.axis, config.axis_radius)
        frame = radial_frame(center, references, axis=axis, up_from=up_from, name=f"{mesh.name}: reference points")
    angles = 2 * np.pi * np.arange(config.lines) / config.lines
    seconds["levels_and_frame"] = time.perf_counter() - start
    return DescriptionStages(mesh, U, potential, levels, frame, face, angles, h, eps, eps_p, config, seconds)


def _check_solver(solver: GeodesicSolver, mesh: FaceMesh, config: DescriptorConfig) -> None:
    """Refuse a solver of another geodesic method, time factor or mesh than ``config`` and ``mesh``'s."""
    def how(method, factor):
        return f"{method}, heat_time_factor {factor:g}" if method == "heat" else method

    if solver.method != config.geodesic or (
            solver.method == "heat" and solver.heat_time_factor != config.heat_time_factor):
        raise ValueError(f"the solver computes {how(solver.method, solver.heat_time_factor)} geodesics, "
                         f"the config asks for {how(config.geodesic, config.heat_time_factor)}")
    if solver.n_vertices != mesh.n_vertices or not np.array_equal(solver.V[: solver.n_vertices], mesh.V):
        raise ValueError(f"the solver was built on another mesh ({solver.n_vertices} vertices) than "
                         f"{mesh.name} ({mesh.n_vertices} vertices)")


def describe(mesh: FaceMesh, config: DescriptorConfig | None = None, *, solver: GeodesicSolver | None = None,
             **overrides) -> Descriptor:
    """Describe a face by its 3PRL points (or a baseline representation).

    Parameters
    ----------
    mesh : FaceMesh
        A pre-processed face with the landmarks ``right_eye_outer``,
        ``left_eye_outer`` and ``nose_tip`` (and any in ``config.reference``).
        Landmarks are used as points on the surface, not snapped to vertices.
    config : DescriptorConfig, optional
    solver : GeodesicSolver, optional
        The face's solver, to describe it several ways on one set-up (see
        :func:`landmark_solver`); by default one is built for this call.
    **overrides
        Fields of :class:`DescriptorConfig`, e.g. ``describe(mesh, levels=10)``.

    Returns
    -------
    Descriptor

    Raises
    ------
    TprlError
        Missing landmarks, reference points that coincide or are collinear or
        lie on different connected components (a LandmarkError), a level-0 set
        on the mesh boundary, a band ``eps`` that catches no vertex.
    UnreachableVerticesError
        If the mesh has parts that the reference points cannot reach
        (:func:`reference_potentials`).
    """
    stages = describe_stages(mesh, config, solver=solver, **overrides)
    return descriptor_from_stages(stages)


def descriptor_from_stages(stages: DescriptionStages) -> Descriptor:
    """The last step of :func:`describe`: the 3PRL points (or a baseline's) of computed stages, as a Descriptor.

    ``describe(mesh, config)`` is ``descriptor_from_stages(describe_stages(mesh, config))``; splitting the
    two lets a caller keep the stages (for a figure, or to reuse the potentials) and still get the
    descriptor, without computing anything twice.

    Parameters
    ----------
    stages : DescriptionStages
        From :func:`describe_stages`.

    Returns
    -------
    Descriptor
    """
    config = stages.config
    start = time.perf_counter()
    if config.representation == "3prl":
        if config.extract == "exact":
            points, mask = _exact_intersections(stages.radial, stages.levels.values)
        else:
            points, mask = _band_intersections(stages)
    elif config.representation == "levels":
        points, mask = _sample_levels(stages)
    else:
        points, mask = _sample_radial(stages)
    stages.seconds["intersections"] = time.perf_counter() - start - stages.seconds.get("radial_curves", 0.0)
    points = np.where(mask[..., None], points, np.nan)
    meta = {
        "mesh": stages.mesh.name,
        "n_vertices": stages.mesh.n_vertices,
        "potential_min": stages.levels.minimum,
        "alpha": stages.levels.alpha,
        "eps": stages.eps,
        "eps_p": stages.eps_p,
        "seconds": dict(stages.seconds),
    }
    curves = {}
    if config.representation == "3prl":
        start = time.perf_counter()
        curves["radial_curves"], curves["radial_mask"] = _radial_curve_samples(
            stages.radial, stages.levels.values, config.curve_samples)
        curves["level_curves"], curves["level_closed"] = _closed_level_samples(stages, config.curve_samples)
        curves["radial_synthesized"] = synthesized_fraction(stages.mesh, curves["radial_curves"],
                                                            curves["radial_mask"])
        curves["level_synthesized"] = synthesized_fraction(stages.mesh, curves["level_curves"],
                                                           curves["level_closed"][:, None]
                                                           & np.ones(config.curve_samples, dtype=bool))
        stages.seconds["curves"] = time.perf_counter() - start
        meta["seconds"] = dict(stages.seconds)
    return Descriptor(points, mask, stages.levels.values.copy(), stages.angles.copy(),
                      stages.frame.center.copy(), stages.frame.matrix,
                      stages.mesh.landmark_points(REFERENCE_LANDMARKS).copy(), config, __version__, meta, **curves)


def synthesized_fraction(mesh: FaceMesh, curves: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The fraction of each curve's samples that lie on the mesh's synthesized surface.

    Parameters
    ----------
    mesh : FaceMesh
        The described mesh; its ``synthesized`` (m,) flags the triangles that
        hole filling made.
    curves : (c, T, 3) float64
        Samples on the surface (NaN where missing).
    mask : (c, T) bool
        Which samples exist.

    Returns
    -------
    (c,) float64
        Each sample takes the flag of its nearest triangle; 0 for a curve with
        no sample, and everywhere when the mesh has no synthesized surface.
    """
    out = np.zeros(len(curves))
    if mesh.synthesized is None or not mask.any():
        return out
    _, faces, _ = igl.point_mesh_squared_distance(curves[mask], mesh.V, mesh.F)
    on = np.zeros(mask.shape)
    on[mask] = mesh.synthesized[faces]
    counts = mask.sum(axis=1)
    np.divide(on.sum(axis=1), counts, out=out, where=counts > 0)
    return out


def _first_reach(u, s, value):
    """Arc length at which a curve's potential ``u`` (along arc lengths ``s``) first reaches ``value``, or None."""
    hit = np.flatnonzero(u >= value)
    if not hit.size:
        return None
    h = int(hit[0])
    if h == 0:
        return 0.0
    w = (value - u[h - 1]) / (u[h] - u[h - 1])
    return float(s[h - 1] + w * (s[h] - s[h - 1]))


def _radial_curve_samples(radial: RadialCurves, values, T: int):
    """Each radial curve at T points evenly spaced by arc length, from C_e to the last level.

    Returns
    -------
    curves : (M, T, 3) float64, NaN where missing
    mask : (M, T) bool
    """
    M = len(radial.angles)
    reach = [_first_reach(u, s, values[-1]) for u, s in zip(radial.values, radial.arc_length)]
    complete = [r for r in reach if r is not None and r > 0]
    curves = np.full((M, T, 3), np.nan)
    mask = np.zeros((M, T), dtype=bool)
    if not complete:
        return curves, mask
    nominal = float(np.median(complete))
    u = np.linspace(0.0, 1.0, T)
    for j, (P, r) in enumerate(zip(radial.points, reach)):
        if len(P) < 2:
            continue
        length = r if r is not None and r > 0 else nominal
        curves[j], mask[j] = _resample_polyline(P, u * length)
    return curves, mask


def _closed_level_samples(stages: DescriptionStages, T: int):
    """Each closed level curve at T points evenly spaced by arc length (see ``Descriptor.level_curves``).

    Returns
    -------
    curves : (K, T, 3) float64, NaN where the level is not closed
    closed : (K,) bool
    """
    K = len(stages.levels.values)
    curves = np.full((K, T, 3), np.nan)
    closed = np.zeros(K, dtype=bool)
    for k, pieces in enumerate(stages.level_curves()):
        P, is_closed = _oriented_level(pieces, stages.frame)
        if P is None or not is_closed or len(P) < 4:
            continue
        length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
        if length <= 0:
            continue
        curves[k], ok = _resample_polyline(P, np.arange(T) / T * length)
        closed[k] = bool(ok.all())
        if not closed[k]:
            curves[k] = np.nan
    return curves, closed


def _exact_intersections(radial: RadialCurves, values):
    """First crossing of each level along each radial polyline, vectorized over all pairs.

    Returns
    -------
    points : (K, M, 3) float64
    mask : (K, M) bool
    """
    K, M = len(values), len(radial.angles)
    P = np.concatenate(radial.points)
    U = np.concatenate(radial.values)
    curve = np.repeat(np.arange(M), [len(p) for p in radial.points])
    # consecutive points of the same curve form its segments
    seg = np.flatnonzero(curve[1:] == curve[:-1])
    a, b = seg, seg + 1
    above_a = U[a][None, :] >= values[:, None]  # (K, S)
    above_b = U[b][None, :] >= values[:, None]
    k, s = np.nonzero(above_a != above_b)
    first = np.full((K, M), np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(first, (k, curve[a[s]]), s)
    mask = first < np.iinfo(np.int64).max
    kk, jj = np.nonzero(mask)
    s = first[kk, jj]
    ua, ub = U[a[s]], U[b[s]]
    w = np.divide(values[kk] - ua, ub - ua, out=np.zeros_like(ua), where=ub != ua)
    points = np.full((K, M, 3), np.nan)
    points[kk, jj] = P[a[s]] + w[:, None] * (P[b[s]] - P[a[s]])
    return points, mask


def _band_intersections(stages: DescriptionStages):
    """Centroid of the vertices in both the level band k and the radial band j (the paper's way)."""
    V = stages.mesh.V
    values, angles, frame = stages.levels.values, stages.angles, stages.frame
    level_in = level_band(stages.potential, values, stages.eps).astype(np.float64)  # (K, n)
    plane_in = np.ascontiguousarray(radial_band(V, frame, angles, stages.eps_p).T, dtype=np.float64)  # (n, M)
    name, h = stages.mesh.name, stages.edge_length
    empty_level = np.flatnonzero(level_in.sum(axis=1) == 0)
    if empty_level.size:
        raise TprlError(
            f"{name}: the level band eps={stages.eps:.3g} catches no vertex at level {int(empty_level[0]) + 1} "
            f"(lambda={values[empty_level[0]]:.4g}); try eps of about {EPS_LEVEL_EDGES * h:.3g} "
            f"({EPS_LEVEL_EDGES:g} x the mean edge length {h:.3g})"
        )
    empty_line = np.flatnonzero(plane_in.sum(axis=0) == 0)
    if empty_line.size:
        raise TprlError(
            f"{name}: the radial band eps_p={stages.eps_p:.3g} catches no vertex on radial curve "
            f"{int(empty_line[0])}; try eps_p of about {EPS_PLANE_EDGES * h:.3g} "
            f"({EPS_PLANE_EDGES:g} x the mean edge length {h:.3g})"
        )
    counts = level_in @ plane_in  # (K, M)
    sums = np.stack([level_in @ (plane_in * V[:, [c]]) for c in range(3)], axis=-1)  # (K, M, 3)
    mask = counts > 0
    points = np.divide(sums, counts[..., None], out=np.full(sums.shape, np.nan), where=mask[..., None])
    return points, mask


def _resample_polyline(P, t):
    """Points at arc lengths ``t`` along polyline ``P`` (p, 3); NaN beyond its end."""
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    out = np.full((len(t), 3), np.nan)
    ok = t <= s[-1] + 1e-12
    for c in range(3):
        out[ok, c] = np.interp(t[ok], s, P[:, c])
    return out, ok


def _sample_radial(stages: DescriptionStages):
    """Radial curves alone: K points per curve, evenly spaced by arc length."""
    radial, values = stages.radial, stages.levels.values
    K, M = len(values), len(radial.angles)
    # arc length at which each radial curve first reaches the last level
    reach = []
    for u, s in zip(radial.values, radial.arc_length):
        hit = np.flatnonzero(u >= values[-1])
        if hit.size:
            reach.append(s[hit[0]])
    if not reach:
        raise TprlError(f"{stages.mesh.name}: no radial curve reaches the last level; cannot sample radial curves")
    length = float(np.median(reach))
    t = length * np.arange(1, K + 1) / K
    points = np.full((K, M, 3), np.nan)
    mask = np.zeros((K, M), dtype=bool)
    for j, P in enumerate(radial.points):
        if len(P) > 1:
            points[:, j], mask[:, j] = _resample_polyline(P, t)
    return points, mask


def _oriented_level(pieces, frame):
    """The longest piece of a level, oriented by angle, and whether it is closed.

    A closed piece starts at its point of least angle (nearest the reference
    half-plane, angle 0) and turns towards increasing angle; it ends with its
    first point repeated.  An open piece runs from its lower-angle end.
    Returns ``(None, False)`` for a level with no piece.
    """
    if not pieces:
        return None, False
    P = max(pieces, key=lambda c: np.linalg.norm(np.diff(c, axis=0), axis=1).sum())
    closed = bool(np.allclose(P[0], P[-1]))
    X = P - frame.center
    theta = np.mod(np.arctan2(X @ frame.side, X @ frame.up), 2 * np.pi)
    if closed:
        P, X, theta = P[:-1], X[:-1], theta[:-1]
        start = int(np.argmin(theta))
        P, X = np.roll(P, -start, axis=0), np.roll(X, -start, axis=0)
        # the direction from the signed area in the (up, side) plane, positive towards increasing
        # angle: the first step alone can be a tie (no angle change) and point either way
        u, v = X @ frame.up, X @ frame.side
        if len(P) > 2 and np.dot(u, np.roll(v, -1)) - np.dot(np.roll(u, -1), v) < 0:
            P = np.concatenate([P[:1], P[1:][::-1]])
        P = np.concatenate([P, P[:1]])
    elif theta[-1] < theta[0]:
        P = P[::-1]
    return P, closed


def _sample_levels(stages: DescriptionStages):
    """Level curves alone: M points per level, evenly spaced by arc length around the curve.

    The curve sampled is the longest piece of each level; samples start where
    the piece is closest to the reference half-plane (angle 0) and go round in
    the direction of increasing angle.
    """
    values, frame = stages.levels.values, stages.frame
    K, M = len(values), len(stages.angles)
    points = np.full((K, M, 3), np.nan)
    mask = np.zeros((K, M), dtype=bool)
    for k, pieces in enumerate(stages.level_curves()):
        P, closed = _oriented_level(pieces, frame)
        if P is None:
            continue
        length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
        end = length if closed else length * (1 + 1e-12)
        t = np.arange(M) / (M if closed else max(M - 1, 1)) * (end if not closed else length)
        points[k], mask[k] = _resample_polyline(P, t)
    return points, mask
