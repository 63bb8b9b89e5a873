"""Pre-processing of a raw face scan: clean, keep the face, fill holes, crop, remesh.

This is the first stage of the pipeline (mesh file -> *clean mesh* -> geodesic
potentials -> ...).  As in the paper, a raw scan is cleaned with MeshLab
(through pymeshlab), the parts not connected to the face are removed, small
holes are filled, and the surface is remeshed isotropically so that every face
of a study has the same number of points at a fine resolution.  Optionally the
face is cropped to a (geodesic or Euclidean) disk around the nose tip.  Raw
scans (stereo or structured light, phones) can also have their spikes and
outlying vertices removed, their eye and brow holes filled by size in mm, and
a coarse sampling subdivided before remeshing
(:meth:`PreprocessConfig.for_raw_scans` turns these on).

The steps run in this order, each one only if the configuration asks for it:

1. ``clean`` -- merge duplicate vertices, remove duplicate faces, zero-area
   faces and unreferenced vertices;
2. ``repair_non_manifold`` -- remove the faces on non-manifold edges, split
   non-manifold vertices;
3. ``remove_outliers`` -- remove the vertices that stand far off the plane of
   their neighbours, with their faces;
4. ``remove_spikes`` -- remove the triangles with an edge far longer than the
   median edge, then the vertices no face uses;
5. ``keep_component`` -- keep the connected component holding the landmarks
   (or the largest one);
6. ``close_holes`` -- fill the holes up to a given number of edges or size in
   mesh units, never the outer border; then ``close_holes_near`` -- fill, whatever
   their size, the holes near the reference points or the level-0 set of the summed
   potential (the filled faces are flagged as synthesized surface);
7. (a check, not a step: with ``min_area`` set, a scan left too small by the
   cleaning is a :class:`~tprl.errors.PreprocessError`);
8. ``crop`` -- keep the surface within a radius of the nose tip;
9. ``upsample`` -- subdivide a mesh far coarser than the remeshing target;
10. ``remesh`` -- isotropic explicit remeshing to a vertex count or edge length;
11. ``landmarks`` -- carry every landmark over to a vertex of the new mesh.

pymeshlab's ``MeshSet`` never leaves this module: :func:`preprocess` takes and
returns a :class:`~tprl.mesh.FaceMesh`.  The configuration, :class:`PreprocessConfig`, lives in
:mod:`tprl.config.preprocess` (and is exported here), which needs neither pymeshlab nor scipy.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import igl
import numpy as np
import pymeshlab
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import ConvexHull, QhullError

from tprl.config.preprocess import (DEFAULT_TARGET_VERTICES, MIN_TARGET_VERTICES, RAW_OPTION, PreprocessConfig,
                                   with_preprocess_overrides)
from tprl.errors import LandmarkError, PreprocessError
from tprl.mesh import (
    REFERENCE_LANDMARKS,
    FaceMesh,
    boundary_edges,
    check_landmarks_on_surface,
    check_surface,
    compact,
    connected_components,
    edge_lengths,
    landmark_tolerance,
    mean_edge_length,
    mesh_edges,
)

__all__ = ["DEFAULT_TARGET_VERTICES", "RAW_OPTION", "PreprocessConfig", "PreprocessStep", "PreprocessResult",
           "preprocess"]

logger = logging.getLogger(__name__)

#: Shortest remeshing edge length, as a fraction of the bounding-box diagonal.
MIN_EDGE_FRACTION = 1e-3
#: Relative error on the vertex count that remeshing aims at, and the most it accepts.
VERTEX_COUNT_AIM = 0.03
VERTEX_COUNT_TOLERANCE = 0.05
#: Most remeshing rounds spent correcting the edge length towards a vertex count.
MAX_REMESH_ROUNDS = 6
#: ``remove_outliers`` never removes a vertex that stands less than this many ring radii off the
#: plane of its neighbours, whatever the statistics say.  A smooth surface sampled by its mesh stays
#: far below it (at most 0.42 measured on the built-in faces, 0.36 on their range-grid resamplings);
#: 1 is a vertex raised 45 degrees above its ring.
OUTLIER_MIN_HEIGHT = 1.0
#: Most rounds of ``remove_outliers`` (each removes the worst vertex of every neighbourhood).
MAX_OUTLIER_ROUNDS = 5
#: ``upsample`` subdivides when the mean edge is more than this many target edge lengths.
UPSAMPLE_RATIO = 1.5
#: Most subdivision iterations of ``upsample`` (each one quadruples the faces).
MAX_UPSAMPLE_ITERATIONS = 3
#: The level-0 set ``close_holes_near`` keeps holes away from: the vertices whose summed potential is
#: within this many mean edge lengths of its minimum (the description's default ``eps``).
LEVEL_ZERO_EDGES = 2.0
#: ``close_holes_near`` bridges the mouth of a notch of the border at most this many times its distance
#: wide (25 mm for the raw preset's 10 mm) ...
BRIDGE_EDGES = 2.5
#: ... when the notch runs along the border at least this many times the mouth's width.
NOTCH_RATIO = 4.0
#: Most rounds of ``close_holes_near`` (each fills the holes near the minimum of the potential, then
#: measures the potential again on the filled surface).
MAX_NEAR_ROUNDS = 4


# pymeshlab renamed its absolute-value parameter type (AbsoluteValue -> PureValue in 2022.2).
_ABSOLUTE_VALUE = getattr(pymeshlab, "PureValue", None) or getattr(pymeshlab, "AbsoluteValue")


@dataclass(frozen=True)
class PreprocessStep:
    """What one pre-processing step changed.

    Attributes
    ----------
    name : str
        The step: ``"clean"``, ``"repair_non_manifold"``, ``"remove_spikes"``,
        ``"remove_outliers"``, ``"keep_component"``, ``"close_holes"``,
        ``"crop"``, ``"upsample"``, ``"remesh"``, ``"remove_degenerate"`` (after
        remeshing, when it left faces of zero area) or ``"landmarks"``.
    n_vertices_before, n_vertices_after, n_faces_before, n_faces_after : int
        Mesh size around the step.
    detail : str
        A sentence on what the step did.
    """

    name: str
    n_vertices_before: int
    n_vertices_after: int
    n_faces_before: int
    n_faces_after: int
    detail: str


@dataclass(frozen=True, eq=False)
class PreprocessResult:
    """The pre-processed mesh and what each step did.

    Attributes
    ----------
    mesh : FaceMesh
        The new mesh, with the input's name and its landmarks moved to vertices.
    log : tuple of PreprocessStep
        One entry per step that ran, in order.
    config : PreprocessConfig or None
        The configuration that produced it.
    """

    mesh: FaceMesh
    log: tuple[PreprocessStep, ...]
    config: PreprocessConfig | None = None

    def summary(self) -> str:
        """A few lines for the CLI: one per step, with the sizes and what changed."""
        if not self.log:
            return f"{self.mesh.name}: nothing to do"
        first, last = self.log[0], self.log[-1]
        lines = [
            f"{self.mesh.name}: {first.n_vertices_before} -> {last.n_vertices_after} vertices, "
            f"{first.n_faces_before} -> {last.n_faces_after} faces"
        ]
        width = max(len(step.name) for step in self.log)
        for step in self.log:
            lines.append(
                f"  {step.name:<{width}}  {step.n_vertices_before:>7} -> {step.n_vertices_after:<7} vertices"
                f"  {step.n_faces_before:>7} -> {step.n_faces_after:<7} faces  {step.detail}"
            )
        return "\n".join(lines)


def preprocess(mesh: FaceMesh, config: PreprocessConfig | None = None, **overrides) -> PreprocessResult:
    """Clean, repair, select, fill, crop and remesh a face scan.

    Parameters
    ----------
    mesh : FaceMesh
        The raw scan.  Its arrays are not modified.
    config : PreprocessConfig, optional
        What to do; the defaults of :class:`PreprocessConfig` if omitted.
    **overrides
        Fields of :class:`PreprocessConfig` that replace those of ``config``,
        e.g. ``preprocess(mesh, target_vertices=12000)`` (the remeshing
        options are replaced together: ``target_edge_length=1.5`` drops the
        vertex count).

    Returns
    -------
    PreprocessResult
        The new mesh (same name; landmarks moved onto its vertices) and the log
        of the steps.  Each step is also logged on the ``"tprl.preprocess"`` logger.

    Raises
    ------
    TypeError
        If ``mesh`` is not a FaceMesh, ``config`` not a PreprocessConfig, or an
        override is not a configuration field.
    ValueError
        If an override has a bad value.
    MeshFormatError
        If no step can work on the mesh (:func:`tprl.mesh.check_surface`: no
        triangle with an area, no vertex inside the surface, vertices strewn far
        beyond its resolution); the message names the mesh.
    LandmarkError
        If a landmark is farther from the surface than the tolerance (before
        processing, or after a step removed the surface around it), if the
        landmarks lie on different components with ``keep_component="landmarks"``,
        or if a crop is asked of a mesh without a ``"nose_tip"``.
    PreprocessError
        If a step leaves the mesh empty, the cleaned scan is smaller than
        ``min_area`` or has fewer than :data:`MIN_TARGET_VERTICES` vertices
        (with ``min_area`` set), a pymeshlab filter fails, or the remeshing
        target is absurd or cannot be met within 5 %.

    Examples
    --------
    >>> from tprl.surfaces import bumpy_disk
    >>> V, F = bumpy_disk(60.0, n_vertices=2000)
    >>> result = preprocess(FaceMesh(V, F, name="disk"), target_vertices=3000)
    >>> abs(result.mesh.n_vertices - 3000) <= 150
    True
    >>> [step.name for step in result.log]
    ['clean', 'repair_non_manifold', 'keep_component', 'close_holes', 'remesh', 'landmarks']
    """
    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
    config = with_preprocess_overrides(config, overrides)
    return _Run(mesh, config).run()


class _Run:
    """One pre-processing run: the current (V, F), the original landmarks and the log."""

    def __init__(self, mesh: FaceMesh, config: PreprocessConfig):
        self.mesh = mesh
        self.config = config
        # The FaceMesh arrays are read-only; steps build new arrays, never write into these.
        self.V, self.F = mesh.V, mesh.F
        self.names = list(mesh.landmarks)
        self.points = (
            np.stack([mesh.landmarks[n] for n in self.names]) if self.names else np.zeros((0, 3))
        )
        self.log: list[PreprocessStep] = []
        self.tolerance = (landmark_tolerance(mesh.V, mesh.F) if config.landmark_tolerance is None
                          else config.landmark_tolerance)
        #: (V, F, flags) of the mesh after hole filling, flags marking the faces it added; None if none
        self.filled = None

    def run(self) -> PreprocessResult:
        c = self.config
        check_surface(self.V, self.F, name=self.mesh.name)
        self._check_landmarks_on_surface()
        if c.clean:
            self._step("clean", _clean)
        if c.repair_non_manifold:
            self._step("repair_non_manifold", _repair_non_manifold)
        # Outliers first: removing a spike's long triangles can leave its tip on a border, where
        # no ring surrounds it to judge it by; the outlier test removes the whole vertex.
        if c.remove_outliers is not None:
            self._step("remove_outliers", lambda V, F: _remove_outliers(
                V, F, c.remove_outliers, split_non_manifold=c.repair_non_manifold))
        if c.remove_spikes is not None:
            self._step("remove_spikes", lambda V, F: _remove_spikes(
                V, F, c.remove_spikes, split_non_manifold=c.repair_non_manifold))
        self._step("keep_component", self._keep_component)
        before_filling = self.F
        if c.close_holes is not None or c.close_holes_diameter is not None:
            self._step("close_holes", lambda V, F: _close_holes(
                V, F, max_edges=c.close_holes, max_diameter=c.close_holes_diameter))
        if c.close_holes_near is not None:
            self._step("close_holes_near", self._close_holes_near)
        self.filled = _filled_surface(self.V, before_filling, self.F)
        if c.min_area is not None:
            self._check_usable()
        if c.crop_radius is not None:
            self._step("crop", self._crop)
        if c.remesh and c.upsample and (c.target_vertices is not None or c.target_edge_length is not None):
            self._step("upsample", self._upsample)
        if c.remesh:
            self._step("remesh", self._remesh)
            # Remeshing can leave needle triangles of numerically zero area at the border (a
            # singular Laplacian: heat geodesics solve to NaN) and, rarely, split off an island.
            if _degenerate_faces(self.V, self.F).any():
                self._step("remove_degenerate", _remove_degenerate_faces)
            if c.keep_component != "all" and _face_components(self.F, len(self.V))[0] > 1:
                self._step("keep_component", self._keep_component)
        landmarks = self._carry_landmarks()
        synthesized = _synthesized_faces(self.V, self.F, self.filled)
        return PreprocessResult(FaceMesh(self.V, self.F, landmarks, self.mesh.name, synthesized), tuple(self.log), c)

    # -- bookkeeping -------------------------------------------------------

    def _step(self, name, function):
        """Run ``function(V, F) -> (V, F, detail)``, check the result and log it; its errors name the mesh."""
        try:
            V, F, detail = function(self.V, self.F)
        except PreprocessError as exc:
            if str(exc).startswith(f"{self.mesh.name}:"):
                raise
            raise PreprocessError(f"{self.mesh.name}: {exc}") from exc
        if len(F) == 0:
            raise PreprocessError(
                f"{self.mesh.name}: step {name!r} left the mesh empty "
                f"(it had {len(self.V)} vertices and {len(self.F)} faces before)"
            )
        self._record(name, V, F, detail)
        if V is self.V and F is self.F or (V.shape == self.V.shape and F.shape == self.F.shape
                                           and np.array_equal(F, self.F) and np.array_equal(V, self.V)):
            return  # nothing changed: the landmarks are where they were
        edge_before = mean_edge_length(self.V, self.F) if self.names else 0.0
        self.V, self.F = V, F
        self._check_landmarks_kept(name, edge_before)

    def _record(self, name, V, F, detail):
        step = PreprocessStep(name, len(self.V), len(V), len(self.F), len(F), detail)
        self.log.append(step)
        logger.info(
            "%s: %s: %s (%d -> %d vertices, %d -> %d faces)",
            self.mesh.name, name, detail, step.n_vertices_before, step.n_vertices_after,
            step.n_faces_before, step.n_faces_after,
        )

    def _check_usable(self):
        """Raise PreprocessError if the cleaned mesh is too small to be a face scan."""
        n = len(self.V)
        area = float(igl.doublearea(self.V, self.F).sum()) / 2.0
        if n >= MIN_TARGET_VERTICES and area >= self.config.min_area:
            return
        why = []
        if n < MIN_TARGET_VERTICES:
            why.append(f"{n} vertices are left, fewer than {MIN_TARGET_VERTICES}")
        if area < self.config.min_area:
            why.append(f"its area is {area:.4g}, below min_area={self.config.min_area:g} "
                       "(mesh units squared, mm^2 for a face)")
        changed = [s for s in self.log if s.n_vertices_before != s.n_vertices_after]
        if changed:
            steps = ", ".join(f"{s.name} {s.n_vertices_before} -> {s.n_vertices_after}" for s in changed)
            how = f"vertices: {steps}"
        else:
            how = f"no step removed a vertex: the input has {self.mesh.n_vertices}"
        raise PreprocessError(f"{self.mesh.name}: unusable scan after cleaning: {' and '.join(why)} ({how})")

    # -- landmarks ---------------------------------------------------------

    def _check_landmarks_on_surface(self):
        check_landmarks_on_surface(self.V, self.F, self.points, self.names, source=self.mesh.name,
                                   tolerance=self.config.landmark_tolerance)

    def _check_landmarks_kept(self, step, edge_before):
        """After ``step``, every landmark must still be near the surface.

        A landmark may end up to one mean edge length (the larger of the
        meshes before and after the step) beyond the tolerance: removing a
        face, or remeshing, moves the surface by about that much.
        """
        if not self.names:
            return
        edge = max(edge_before, mean_edge_length(self.V, self.F))
        allowed = self.tolerance + edge
        distances = np.sqrt(igl.point_mesh_squared_distance(self.points, self.V, self.F)[0])
        for name, d in zip(self.names, distances):
            if d > allowed:
                raise LandmarkError(
                    f"{self.mesh.name}: step {step!r} removed the surface around landmark {name!r}: "
                    f"it is now {d:.3g} from the surface, more than the tolerance {self.tolerance:.3g} "
                    f"plus one edge length {edge:.3g}"
                )

    def _carry_landmarks(self):
        """Move each landmark to the nearest vertex of its nearest triangle on the final mesh."""
        if not self.names:
            self._record("landmarks", self.V, self.F, "no landmarks")
            return {}
        vertices = _nearest_vertices(self.points, self.V, self.F)
        moved = np.linalg.norm(self.V[vertices] - self.points, axis=1)
        for name, d in zip(self.names, moved):
            if d > self.tolerance:
                logger.warning(
                    "%s: landmark %r moved %.3g to reach the processed surface, more than the "
                    "tolerance %.3g (was its part of the surface cropped or removed?)",
                    self.mesh.name, name, d, self.tolerance,
                )
        detail = ", ".join(f"{n} moved {d:.3g}" for n, d in zip(self.names, moved))
        self._record("landmarks", self.V, self.F, detail)
        return {n: self.V[v].copy() for n, v in zip(self.names, vertices)}

    def _anchor_landmarks(self):
        """Names and points of the landmarks that decide the component to keep."""
        reference = [n for n in REFERENCE_LANDMARKS if n in self.mesh.landmarks]
        names = reference or self.names
        return names, np.stack([self.mesh.landmarks[n] for n in names])

    # -- steps that need the run's landmarks or config ---------------------

    def _keep_component(self, V, F):
        n_components, labels = _face_components(F, len(V))
        mode = self.config.keep_component
        if n_components == 1:
            V, F, _ = compact(V, F)
            return V, F, "a single component"
        if mode == "all":
            V, F, _ = compact(V, F)
            return V, F, f"kept all {n_components} components"
        if mode == "landmarks" and self.names:
            names, points = self._anchor_landmarks()
            faces = igl.point_mesh_squared_distance(points, V, F)[1]
            found = labels[faces]
            if np.unique(found).size > 1:
                parts = ", ".join(f"{n} on component {k}" for n, k in zip(names, found))
                raise LandmarkError(
                    f"{self.mesh.name}: the landmarks lie on different connected components "
                    f"({parts}): they must all lie on the face, the component the pre-processing keeps; check the "
                    "landmarks"
                )
            chosen = int(found[0])
            how = f"the component holding {', '.join(names)}"
        else:
            area = np.bincount(labels, weights=igl.doublearea(V, F) / 2.0, minlength=n_components)
            chosen = int(area.argmax())
            how = "the largest component (by area)"
        V, F, _ = compact(V, F[labels == chosen])
        return V, F, f"kept {how} of {n_components}"

    def _close_holes_near(self, V, F):
        reference = [n for n in REFERENCE_LANDMARKS if n in self.mesh.landmarks]
        if len(reference) < len(REFERENCE_LANDMARKS):
            return V, F, "no hole filled: the mesh does not have the three reference landmarks"
        points = np.stack([self.mesh.landmarks[n] for n in reference])
        return _close_holes_near(V, F, points, self.config.close_holes_near)

    def _crop(self, V, F):
        if "nose_tip" not in self.mesh.landmarks and self.config.crop_without_nose == "skip":
            return V, F, "no crop: the mesh has no 'nose_tip' landmark"
        if "nose_tip" not in self.mesh.landmarks:
            have = ", ".join(sorted(self.mesh.landmarks)) or "none"
            raise LandmarkError(
                f"{self.mesh.name}: crop_radius is set but the mesh has no 'nose_tip' landmark "
                f"(has: {have})"
            )
        radius, metric = self.config.crop_radius, self.config.crop_metric
        nose = self.mesh.landmarks["nose_tip"][None, :]
        # Distances are measured on the component of the nose tip only, so that
        # no vertex is unreachable from the source.
        n_components, labels = _face_components(F, len(V))
        if n_components > 1:
            face = igl.point_mesh_squared_distance(nose, V, F)[1][0]
            V, F, _ = compact(V, F[labels == labels[face]])
        if metric == "euclidean":
            distance = np.linalg.norm(V - nose, axis=1)
        else:
            # Imported here: geodesics is a later pipeline stage, and pre-processing
            # without a geodesic crop must not depend on it.
            from tprl.geodesics import geodesic_distances

            source = _nearest_vertices(nose, V, F)
            distance = geodesic_distances(V, F, source, method="dijkstra")[0]
        inside = (distance[F] <= radius).all(axis=1)
        V, F, _ = compact(V, F[inside])
        if len(F) == 0:
            return V, F, ""
        n_components, labels = _face_components(F, len(V))
        if n_components > 1:
            face = igl.point_mesh_squared_distance(nose, V, F)[1][0]
            V, F, _ = compact(V, F[labels == labels[face]])
        return V, F, f"kept the surface within {metric} distance {radius:.4g} of the nose tip"

    def _upsample(self, V, F):
        c = self.config
        area = float(igl.doublearea(V, F).sum()) / 2.0
        if c.target_vertices is not None:
            target = _edge_for_count(c.target_vertices, area, _diagonal(V))
            what = f"the edge length {target:.4g} that target_vertices={c.target_vertices} needs"
        else:
            target = c.target_edge_length
            _check_edge_length(target, area, _diagonal(V))
            what = f"target_edge_length={target:.4g}"
        return _upsample(V, F, target, what)

    def _remesh(self, V, F):
        c = self.config
        diagonal = _diagonal(V)
        area = float(igl.doublearea(V, F).sum()) / 2.0
        if c.target_vertices is not None:
            return _remesh_to_count(V, F, c.target_vertices, c.remesh_iterations, area, diagonal,
                                    check_surface=c.remesh_check_surface)
        if c.target_edge_length is not None:
            length = c.target_edge_length
            _check_edge_length(length, area, diagonal)
            how = f"edge length {length:.4g}"
        else:
            length = mean_edge_length(V, F)
            how = f"edge length {length:.4g} (the mean edge length before)"
        V, F = _isotropic_remesh(V, F, length, c.remesh_iterations, check_surface=c.remesh_check_surface)
        return V, F, f"isotropic remeshing, {c.remesh_iterations} iterations, {how}"


# -- pymeshlab ---------------------------------------------------------------


def _meshset(V, F, *, face_flags=None):
    """A MeshSet holding ``(V, F)``; ``face_flags`` (m,) bool become the face quality."""
    kwargs = {}
    if face_flags is not None:
        kwargs["f_scalar_array"] = face_flags.astype(np.float64)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F.astype(np.int32), **kwargs))
    return ms


def _arrays(ms):
    """The current mesh of ``ms`` as fresh, compact (V, F) arrays."""
    m = ms.current_mesh()
    if not m.is_compact():
        m.compact()
    V = np.ascontiguousarray(m.vertex_matrix(), dtype=np.float64)
    F = np.ascontiguousarray(m.face_matrix(), dtype=np.int64)
    return V, F


def _apply(ms, filter_name, **parameters):
    """Run a pymeshlab filter, turning its exception into a PreprocessError."""
    try:
        return getattr(ms, filter_name)(**parameters)
    except pymeshlab.PyMeshLabException as error:
        raise PreprocessError(f"pymeshlab filter {filter_name} failed: {error}") from error


def _counts(ms):
    m = ms.current_mesh()
    return m.vertex_number(), m.face_number()


def _clean(V, F):
    """Merge duplicate vertices; remove duplicate faces, zero-area faces, unused vertices."""
    ms = _meshset(V, F)
    n_v, n_f = _counts(ms)
    _apply(ms, "meshing_remove_duplicate_vertices")
    merged = n_v - _counts(ms)[0]
    _apply(ms, "meshing_remove_duplicate_faces")
    duplicate_faces = n_f - _counts(ms)[1]
    _apply(ms, "meshing_remove_null_faces")
    null_faces = n_f - duplicate_faces - _counts(ms)[1]
    n_v = _counts(ms)[0]
    _apply(ms, "meshing_remove_unreferenced_vertices")
    unreferenced = n_v - _counts(ms)[0]
    V, F = _arrays(ms)
    detail = (
        f"merged {merged} duplicate vertices, removed {duplicate_faces} duplicate faces, "
        f"{null_faces} zero-area faces and {unreferenced} unreferenced vertices"
    )
    return V, F, detail


#: A triangle whose area is below this fraction of the squared mean edge length is degenerate.
DEGENERATE_AREA = 1e-8
#: The pre-processing algorithm's revision: part of the cache key of a pre-processed mesh
#: (bump it when a change to the steps changes their output for the same config).
PREPROCESS_REVISION = 3


def _degenerate_faces(V, F) -> np.ndarray:
    """(m,) bool: the faces of numerically zero area (collinear vertices)."""
    h = mean_edge_length(V, F)
    return igl.doublearea(V, F) / 2.0 < DEGENERATE_AREA * h * h


def _remove_degenerate_faces(V, F):
    """Remove the faces of numerically zero area, then the vertices no face uses."""
    bad = _degenerate_faces(V, F)
    V, F, _ = compact(V, F[~bad])
    return V, F, f"removed {int(bad.sum())} faces of numerically zero area (area < {DEGENERATE_AREA:g} h^2)"


def _repair_non_manifold(V, F):
    """Remove the faces on non-manifold edges, then split non-manifold vertices."""
    ms = _meshset(V, F)
    n_f = _counts(ms)[1]
    _apply(ms, "meshing_repair_non_manifold_edges", method="Remove Faces")
    removed = n_f - _counts(ms)[1]
    n_v = _counts(ms)[0]
    _apply(ms, "meshing_repair_non_manifold_vertices", vertdispratio=0)
    split = _counts(ms)[0] - n_v
    _apply(ms, "meshing_remove_unreferenced_vertices")
    V, F = _arrays(ms)
    detail = (
        f"removed {removed} faces on non-manifold edges, "
        f"added {split} vertices splitting non-manifold vertices"
    )
    return V, F, detail


def _split_non_manifold_vertices(V, F):
    """Split the vertices where two fans of faces touch (MeshLab); ``(V, F, number of vertices added)``."""
    if igl.is_vertex_manifold(F)[np.unique(F)].all():
        return V, F, 0
    ms = _meshset(V, F)
    n_v = _counts(ms)[0]
    _apply(ms, "meshing_repair_non_manifold_vertices", vertdispratio=0)
    added = _counts(ms)[0] - n_v
    V, F = _arrays(ms)
    return V, F, added


def _after_removal(V, F, detail, split_non_manifold):
    """Finish a removal step: split the non-manifold vertices it left, if asked, and say so."""
    if not split_non_manifold or len(F) == 0:  # an empty mesh is reported by the step
        return V, F, detail
    V, F, added = _split_non_manifold_vertices(V, F)
    if added:
        detail += f"; added {added} vertices splitting the non-manifold vertices it left"
    return V, F, detail


def _remove_spikes(V, F, ratio, *, split_non_manifold):
    """Remove the triangles with an edge longer than ``ratio`` times the median edge, then unused vertices."""
    median = float(np.median(edge_lengths(V, mesh_edges(F))))
    limit = ratio * median
    longest = np.max([np.linalg.norm(V[F[:, i]] - V[F[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=0)
    long = longest > limit
    criterion = f"an edge longer than {ratio:g} times the median edge length {median:.4g} (= {limit:.4g})"
    if not long.any():
        return V, F, f"no triangle has {criterion}"
    V_new, F_new, _ = compact(V, F[~long])
    detail = (f"removed {int(long.sum())} triangles with {criterion} and the {len(V) - len(V_new)} "
              "vertices no face used any more")
    return _after_removal(V_new, F_new, detail, split_non_manifold)


def _remove_outliers(V, F, deviations, *, split_non_manifold):
    """Remove the vertices far off the plane of their ring (see ``PreprocessConfig.remove_outliers``)."""
    height = _ring_heights(V, F)
    judged = np.isfinite(height)
    if not judged.any():
        return V, F, "no interior vertex to judge"
    values = height[judged]
    mean, deviation = float(values.mean()), float(values.std())
    limit = max(mean + deviations * deviation, OUTLIER_MIN_HEIGHT)
    criterion = (f"standing more than {limit:.3g} ring radii off the plane of their neighbours "
                 f"(the larger of mean + {deviations:g} sd of the heights, "
                 f"{mean + deviations * deviation:.3g}, and the floor {OUTLIER_MIN_HEIGHT:g})")
    n_vertices, n_faces = len(V), len(F)
    rounds = 0
    while rounds < MAX_OUTLIER_ROUNDS:
        outlier = height > limit  # NaN (border, unused) compares False
        if not outlier.any():
            break
        # Only the highest vertex of each neighbourhood goes: a spike's neighbours stand off
        # the (tilted) plane of their ring only as long as the spike is there.
        E = mesh_edges(F)
        neighbour_max = np.full(len(V), -np.inf)
        h = np.where(np.isfinite(height), height, -np.inf)
        np.maximum.at(neighbour_max, E[:, 0], h[E[:, 1]])
        np.maximum.at(neighbour_max, E[:, 1], h[E[:, 0]])
        remove = outlier & (height >= neighbour_max)
        V, F, _ = compact(V, F[~remove[F].any(axis=1)])
        rounds += 1
        if len(F) == 0:
            break
        height = _ring_heights(V, F)
    if rounds == 0:
        return V, F, f"no vertex {criterion}"
    detail = (f"removed {n_vertices - len(V)} vertices {criterion} and their {n_faces - len(F)} faces, "
              f"in {rounds} round" + ("s" if rounds > 1 else ""))
    return _after_removal(V, F, detail, split_non_manifold)


def _close_holes(V, F, *, max_edges, max_diameter=None):
    """Fill the holes of at most ``max_edges`` boundary edges or ``max_diameter`` across, never an outer border.

    The holes are chosen here (every boundary loop but the longest of each
    component); MeshLab's *Close Holes* fills those whose faces are selected.
    Either criterion may be None (not both).
    """
    loops = _boundary_loops(V, F)
    inner = [loop for loop in loops if not loop.outer]
    diameters = [_loop_diameter(V, loop) if max_diameter is not None else math.inf for loop in inner]
    chosen = [(loop, d) for loop, d in zip(inner, diameters)
              if (max_edges is not None and loop.n_edges <= max_edges)
              or (max_diameter is not None and d <= max_diameter)]
    holes = [loop for loop, _ in chosen]
    too_big = len(inner) - len(holes)
    criteria = []
    if max_edges is not None:
        criteria.append(f"{max_edges} edges")
    if max_diameter is not None:
        criteria.append(f"diameter {max_diameter:g}")
    limit = " or ".join(criteria)
    if not holes:
        return V, F, f"no hole of at most {limit} ({too_big} larger left open)"
    on_hole = np.zeros(len(V), dtype=bool)
    for loop in holes:
        on_hole[loop.vertices] = True
    selected = on_hole[F].any(axis=1)
    ms = _meshset(V, F, face_flags=selected)
    _apply(ms, "compute_selection_by_condition_per_face", condselect="fq > 0.5")
    # MeshLab closes the holes with *fewer* than maxholesize boundary edges.
    out = _apply(
        ms, "meshing_close_holes", maxholesize=max(loop.n_edges for loop in holes) + 1,
        selected=True, newfaceselected=False, selfintersection=True, refinehole=False,
    )
    V_new, F_new = _arrays(ms)
    outer_before = sum(1 for loop in loops if loop.outer)
    loops_after = _boundary_loops(V_new, F_new)
    if sum(1 for loop in loops_after if loop.outer) < outer_before:
        raise PreprocessError(
            f"close_holes: MeshLab closed an outer border (close_holes={max_edges}, "
            f"close_holes_diameter={max_diameter}); use a smaller size"
        )
    closed = len(loops) - len(loops_after)
    if max_diameter is None:
        sizes = ", ".join(str(loop.n_edges) for loop in sorted(holes, key=lambda h: h.n_edges))
    else:
        sizes = "; ".join(f"{loop.n_edges} edges, diameter {d:.3g}"
                          for loop, d in sorted(chosen, key=lambda hole: hole[1]))
    detail = f"closed {closed} of {len(holes)} holes of at most {limit} (sizes {sizes})"
    if isinstance(out, dict) and "new_faces" in out:
        detail += f" with {out['new_faces']} new faces"
    if closed < len(holes):
        detail += (f"; {len(holes) - closed} left partly open (MeshLab refuses the triangles that "
                   "would cross the surface)")
    if too_big:
        detail += f"; {too_big} larger holes left open"
    return V_new, F_new, detail


def _close_holes_near(V, F, points, distance):
    """Fill every inner hole within ``distance`` of ``points`` or of the level-0 set of their summed potential.

    See ``PreprocessConfig.close_holes_near``.  ``points`` (3, 3) are the
    reference points; the potential is the sum of their edge-Dijkstra
    distances from the vertices nearest to them, and its level-0 set the
    vertices within :data:`LEVEL_ZERO_EDGES` mean edge lengths of its minimum
    (the description's default band).  Distances to the holes are straight-line.
    """
    outer_before = sum(1 for loop in _boundary_loops(V, F) if loop.outer)
    filled, rounds, left, bridges = [], 0, 0, []
    while rounds < MAX_NEAR_ROUNDS:
        loops = _boundary_loops(V, F)
        inner = [loop for loop in loops if not loop.outer]
        U3 = _summed_edge_potential(V, F, points)
        in_zero = U3 <= U3.min() + LEVEL_ZERO_EDGES * mean_edge_length(V, F)
        zero = V[in_zero]
        on_outer = np.zeros(len(V), dtype=bool)
        for loop in loops:
            if loop.outer:
                on_outer[loop.vertices] = True
        if (in_zero & on_outer).any():
            # The level-0 set runs into the outer border: a notch of missing surface that opens onto the
            # border (a gap between the eyes and the nose reaching the side of the scan).  Bridging its
            # mouth makes it a hole, which the next round fills.
            bridged = _bridge_notch(V, F, np.flatnonzero(in_zero & on_outer), BRIDGE_EDGES * distance)
            if bridged is not None:
                F, chord, arc = bridged
                bridges.append((chord, arc))
                rounds += 1
                continue
        if not inner:
            break
        near = []
        for loop in inner:
            X = V[loop.vertices]
            to_point = float(np.sqrt(((X[:, None, :] - points[None, :, :]) ** 2).sum(axis=2).min()))
            to_zero = float(np.sqrt(((X[:, None, :] - zero[None, :, :]) ** 2).sum(axis=2).min()))
            if to_point <= distance or to_zero <= distance:
                near.append((loop, to_point, to_zero))
        if not near:
            break
        rounds += 1
        on_hole = np.zeros(len(V), dtype=bool)
        for loop, _, _ in near:
            on_hole[loop.vertices] = True
        ms = _meshset(V, F, face_flags=on_hole[F].any(axis=1))
        _apply(ms, "compute_selection_by_condition_per_face", condselect="fq > 0.5")
        _apply(ms, "meshing_close_holes", maxholesize=max(loop.n_edges for loop, _, _ in near) + 1,
               selected=True, newfaceselected=False, selfintersection=False, refinehole=False)
        V_new, F_new = _arrays(ms)
        if len(F_new) == len(F):
            left = len(near)
            break
        V, F = V_new, F_new
        filled.extend(near)
        still = np.zeros(len(V), dtype=bool)
        for loop in _boundary_loops(V, F):
            if not loop.outer:
                still[loop.vertices] = True
        left = sum(1 for loop, _, _ in near if still[loop.vertices].any())
        if left:
            break
    if sum(1 for loop in _boundary_loops(V, F) if loop.outer) < outer_before:
        raise PreprocessError(f"close_holes_near: MeshLab closed an outer border (close_holes_near={distance:g}); "
                              "use a smaller distance")
    bridged = "".join(f"; bridged the {chord:.3g}-wide mouth of a notch of the border {arc:.3g} long around, "
                      "where the level-0 set met the border" for chord, arc in bridges)
    if not filled:
        return V, F, (f"no hole within {distance:g} of a reference point or of the level-0 set of the summed potential"
                      + (f" ({left} found could not be filled)" if left else "") + bridged)
    sizes = "; ".join(f"{loop.n_edges} edges, {to_point:.3g} from a reference point, {to_zero:.3g} from the "
                      "level-0 set" for loop, to_point, to_zero in filled)
    detail = (f"filled {len(filled)} holes within {distance:g} of a reference point or of the level-0 set of the "
              f"summed potential, in {rounds} round" + ("s" if rounds > 1 else "") + f" ({sizes})")
    if left:
        detail += f"; {left} left partly open (MeshLab could not close them)"
    return V, F, detail + bridged


def _bridge_notch(V, F, contact, max_chord):
    """Two triangles across the mouth of the border notch holding the ``contact`` vertices, or None.

    The border circuit is walked in the faces' orientation.  A mouth is a pair
    of its vertices at most ``max_chord`` apart (straight line) whose shorter
    arc along the border holds a contact vertex, is at least
    :data:`NOTCH_RATIO` times as long as the chord, and encloses a thin strip
    (its area over half its length, the strip's mean width, at most
    ``max_chord``: a gap in the surface, not a part of the face); the longest
    such arc is bridged.  The quad between the border edges on either side of
    the mouth splits the border into the outer border and the notch, now a hole.

    Returns
    -------
    F : (m + 2, 3) int64, chord : float, arc : float
    """
    E = boundary_edges(F)
    half = {(int(a), int(b)) for f in F.tolist() for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    following = {}
    for a, b in E.tolist():
        u, v = (a, b) if (a, b) in half else (b, a)
        following.setdefault(u, []).append(v)
    start = int(contact[0])
    if start not in following:
        return None
    L = [start]  # a circuit: each border edge once (a bow-tie vertex comes twice)
    while len(L) <= len(E):
        options = following.get(L[-1])
        if not options:
            return None
        v = options.pop()
        if v == start and not following[start]:
            break
        L.append(v)
    else:
        return None
    L = np.array(L)
    n = len(L)
    if n < 8:
        return None
    steps = np.linalg.norm(V[np.roll(L, -1)] - V[L], axis=1)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    total = s[n]
    P = V[L]
    chord = np.sqrt(((P[:, None, :] - P[None, :, :]) ** 2).sum(axis=2))
    i, j = np.nonzero(np.triu((chord <= max_chord) & (L[:, None] != L[None, :]), k=3))
    forward = s[j] - s[i]  # the arc L[i] -> L[j]
    # the notch runs forward from its first vertex p to its last q: L[i..j], or L[j..n-1, 0..i]
    p = np.where(forward <= total / 2, i, j)
    q = np.where(forward <= total / 2, j, i)
    arc = np.minimum(forward, total - forward)
    keep = arc >= NOTCH_RATIO * chord[i, j]
    is_contact = np.zeros(len(V), dtype=bool)
    is_contact[contact] = True
    for k in np.argsort(-np.where(keep, arc, -np.inf)):
        if not keep[k]:
            break
        notch = np.arange(p[k], p[k] + (q[k] - p[k]) % n + 1) % n
        if not is_contact[L[notch]].any():
            continue
        X = P[notch] - P[notch].mean(axis=0)
        axes = np.linalg.svd(X, full_matrices=False)[2][:2]
        x, y = X @ axes[0], X @ axes[1]
        area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
        if area / (arc[k] / 2) > max_chord:
            continue
        a, b, c, d = L[(p[k] - 1) % n], L[p[k]], L[q[k]], L[(q[k] + 1) % n]
        if len({int(a), int(b), int(c), int(d)}) < 4:
            continue
        new = np.array([[b, a, d], [b, d, c]], dtype=F.dtype)
        return np.concatenate([F, new]), float(chord[i[k], j[k]]), float(arc[k])
    return None


def _summed_edge_potential(V, F, points):
    """(n,) the sum of the edge-Dijkstra distances from the vertices nearest to ``points`` (inf where unreachable)."""
    # Imported here, as in the geodesic crop: pre-processing without this step must not depend on it.
    from tprl.geodesics import geodesic_distances

    sources = _nearest_vertices(points, V, F)
    return geodesic_distances(V, F, sources, method="dijkstra", on_unreachable="inf").sum(axis=0)


def _filled_surface(V, F_before, F_after):
    """``(V, F_after, flags)``, flags (m,) marking the faces hole filling added to ``F_before``; None if none.

    Hole filling adds faces on the existing vertices (no vertex moves or is
    added), so a face is new when its three vertices make no face of ``F_before``.
    """
    if len(F_after) == len(F_before) and np.array_equal(F_after, F_before):
        return None
    old = {tuple(f) for f in np.sort(F_before, axis=1).tolist()}
    flags = np.array([tuple(f) not in old for f in np.sort(F_after, axis=1).tolist()], dtype=bool)
    return (V, F_after, flags) if flags.any() else None


def _synthesized_faces(V, F, filled):
    """(m,) bool: the faces of ``(V, F)`` whose centroid lies on a face hole filling added, or None.

    ``filled`` is :func:`_filled_surface`'s snapshot; the steps after it
    (crop, upsample, remeshing) keep the surface where it was, so each final
    face takes the flag of the snapshot's face nearest to its centroid.
    """
    if filled is None:
        return None
    V_fill, F_fill, flags = filled
    if V is V_fill and F is F_fill:
        return flags.copy()
    centroids = V[F].mean(axis=1)
    _, faces, _ = igl.point_mesh_squared_distance(centroids, V_fill, F_fill)
    return flags[faces]


def _upsample(V, F, target, what):
    """LS3 Loop subdivision until the mean edge is at most ``UPSAMPLE_RATIO * target`` (if it is more)."""
    mean = mean_edge_length(V, F)
    if mean <= UPSAMPLE_RATIO * target:
        return V, F, (f"mean edge length {mean:.4g} is at most {UPSAMPLE_RATIO:g} times {what}: "
                      "no subdivision needed")
    iterations = min(MAX_UPSAMPLE_ITERATIONS, max(1, math.ceil(math.log2(mean / (UPSAMPLE_RATIO * target)))))
    ms = _meshset(V, F)
    # threshold 0: every edge is split, at each iteration
    _apply(ms, "meshing_surface_subdivision_ls3_loop", iterations=iterations, loopweight="Loop",
           threshold=_ABSOLUTE_VALUE(0.0))
    _apply(ms, "meshing_remove_unreferenced_vertices")
    V_new, F_new = _arrays(ms)
    detail = (f"LS3 Loop subdivision, {iterations} iteration" + ("s" if iterations > 1 else "")
              + f": mean edge length {mean:.4g} -> {mean_edge_length(V_new, F_new):.4g}, "
              f"it was more than {UPSAMPLE_RATIO:g} times {what}")
    return V_new, F_new, detail


def _isotropic_remesh(V, F, length, iterations, *, check_surface):
    ms = _meshset(V, F)
    _apply(
        ms, "meshing_isotropic_explicit_remeshing",
        iterations=int(iterations), targetlen=_ABSOLUTE_VALUE(float(length)), checksurfdist=bool(check_surface),
    )
    _apply(ms, "meshing_remove_unreferenced_vertices")
    return _arrays(ms)


def _edge_for_count(target, area, diagonal):
    """The edge length of an equilateral mesh of ``target`` vertices and this area; absurd targets raise."""
    if target < MIN_TARGET_VERTICES:
        raise PreprocessError(
            f"remesh: target_vertices={target} is absurd, at least {MIN_TARGET_VERTICES} are needed"
        )
    length = math.sqrt(2.0 * area / (math.sqrt(3.0) * target))
    if length < MIN_EDGE_FRACTION * diagonal:
        raise PreprocessError(
            f"remesh: target_vertices={target} is absurd for this mesh: it needs edges of about "
            f"{length:.3g}, below {MIN_EDGE_FRACTION:g} of the bounding-box diagonal {diagonal:.4g}"
        )
    return length


def _remesh_to_count(V, F, target, iterations, area, diagonal, *, check_surface):
    """Remesh to ``target`` vertices, correcting the edge length round after round."""
    length = _edge_for_count(target, area, diagonal)
    reached, tried = [], []
    best = None
    for _ in range(MAX_REMESH_ROUNDS):
        V_new, F_new = _isotropic_remesh(V, F, length, iterations, check_surface=check_surface)
        n = len(V_new)
        reached.append(n)
        error = abs(n - target) / target
        if best is None or error < best[0]:
            best = (error, V_new, F_new, length)
        if error <= VERTEX_COUNT_AIM:
            break
        tried.append((length, n))
        length = _next_edge_length(tried, target)
    error, V_new, F_new, length = best
    counts = ", ".join(str(n) for n in reached)
    rounds = f"{len(reached)} round" + ("s" if len(reached) > 1 else "")
    if error > VERTEX_COUNT_TOLERANCE:
        raise PreprocessError(
            f"remesh: could not reach {target} vertices within {VERTEX_COUNT_TOLERANCE:.0%}; "
            f"{rounds} gave {counts} vertices"
        )
    detail = (
        f"isotropic remeshing, {iterations} iterations, edge length {length:.4g}, "
        f"target {target} vertices ({rounds}: {counts})"
    )
    return V_new, F_new, detail


def _next_edge_length(tried, target):
    """The next edge length to try for ``target`` vertices, from the ``(length, count)`` pairs tried so far.

    The count goes as ``1 / length^2``, so the first correction scales the
    length by ``sqrt(count / target)``.  Remeshing is not smooth in the length,
    though: once one length gave too many vertices and another too few, the
    next is interpolated between the closest two (in ``log count`` against
    ``log length``), so the rounds close in instead of swinging around the target.
    """
    length, n = tried[-1]
    above = [(l, c) for l, c in tried if c > target]
    below = [(l, c) for l, c in tried if c < target]
    if not above or not below:
        return length * math.sqrt(n / target)
    (l1, c1), (l2, c2) = min(above, key=lambda p: p[1]), max(below, key=lambda p: p[1])
    if c1 == c2:
        return math.sqrt(l1 * l2)
    f = (math.log(target) - math.log(c1)) / (math.log(c2) - math.log(c1))
    return math.exp(math.log(l1) + f * (math.log(l2) - math.log(l1)))


def _check_edge_length(length, area, diagonal):
    if length < MIN_EDGE_FRACTION * diagonal:
        raise PreprocessError(
            f"remesh: target_edge_length={length:.4g} is absurd for this mesh: below "
            f"{MIN_EDGE_FRACTION:g} of the bounding-box diagonal {diagonal:.4g}"
        )
    estimate = 2.0 * area / (math.sqrt(3.0) * length**2)
    if estimate < MIN_TARGET_VERTICES:
        raise PreprocessError(
            f"remesh: target_edge_length={length:.4g} is absurd for this mesh: it would leave "
            f"about {estimate:.0f} vertices, fewer than {MIN_TARGET_VERTICES}"
        )


# -- numpy helpers -------------------------------------------------------------


@dataclass(frozen=True)
class _Loop:
    vertices: np.ndarray
    n_edges: int
    length: float
    outer: bool


def _boundary_loops(V, F):
    """The boundary loops of ``(V, F)``; the longest of each component is marked outer.

    Not ``igl.boundary_loop_all``: it assumes a manifold boundary, and where two
    loops touch at a vertex (a bow tie, which the removal steps can leave) it
    walks one loop through that vertex and leaves it out of the other.  Here the
    loops are the connected pieces of the boundary-edge graph, so touching loops
    count as one.
    """
    E = boundary_edges(F)
    if len(E) == 0:
        return []
    n = len(V)
    graph = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    _, loop_of_vertex = csgraph.connected_components(graph, directed=False)
    _, component_of_vertex = connected_components(F, n)
    edge_loop = loop_of_vertex[E[:, 0]]
    lengths = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    loops = []
    for label in np.unique(edge_loop):
        in_loop = edge_loop == label
        vertices = np.unique(E[in_loop])
        loops.append((vertices, int(in_loop.sum()), float(lengths[in_loop].sum()),
                      int(component_of_vertex[vertices[0]])))
    outer = {}
    for i, (_, _, length, component) in enumerate(loops):
        if component not in outer or length > loops[outer[component]][2]:
            outer[component] = i
    outer_indices = set(outer.values())
    return [_Loop(v, k, length, i in outer_indices) for i, (v, k, length, _) in enumerate(loops)]


def _loop_diameter(V, loop):
    """Size of a hole: the diameter of the disk of the area of its loop's convex hull in the loop's plane."""
    P = V[loop.vertices]
    P = P - P.mean(axis=0)
    axes = np.linalg.svd(P, full_matrices=False)[2][:2]
    try:
        area = ConvexHull(P @ axes.T).volume  # in 2-D the "volume" is the area
    except QhullError:  # all on a line: a hole of no area
        return 0.0
    return 2.0 * math.sqrt(area / math.pi)


def _ring_heights(V, F):
    """(n,) height of each interior vertex above the least-squares plane of its one-ring neighbours.

    The height is divided by the ring's root-mean-square radius (distance of
    the neighbours from their centroid), so that it does not depend on the
    resolution: about h * curvature / 2 on a smooth surface of edge length h,
    the height over the edge length for a spike.  NaN for the vertices not
    judged: on the border, unused, or with a degenerate ring.
    """
    n = len(V)
    E = mesh_edges(F)
    I = np.concatenate([E[:, 0], E[:, 1]])
    J = np.concatenate([E[:, 1], E[:, 0]])
    D = V[J] - V[I]  # neighbours relative to the vertex
    degree = np.bincount(I, minlength=n).astype(np.float64)
    weight = 1.0 / np.maximum(degree, 1.0)
    centroid = np.stack([np.bincount(I, D[:, a], minlength=n) for a in range(3)], axis=1) * weight[:, None]
    covariance = np.empty((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            covariance[:, a, b] = covariance[:, b, a] = np.bincount(I, D[:, a] * D[:, b], minlength=n) * weight
    covariance -= centroid[:, :, None] * centroid[:, None, :]
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    normal = eigenvectors[:, :, 0]  # the direction of least spread
    height = np.abs((centroid * normal).sum(axis=1))
    radius = np.sqrt(np.maximum(eigenvalues.sum(axis=1), 0.0))
    on_border = np.zeros(n, dtype=bool)
    on_border[boundary_edges(F).ravel()] = True
    judged = (degree >= 3) & ~on_border & (eigenvalues[:, 1] > 1e-6 * eigenvalues[:, 2]) & (radius > 0)
    out = np.full(n, np.nan)
    out[judged] = height[judged] / radius[judged]
    return out


def _face_components(F, n_vertices):
    """Connected components of the faces: (count, label of each face).

    Faces are connected through their vertices, like :func:`~tprl.mesh.connected_components`
    (``igl.facet_components`` connects them through edges only, and splits a bow tie).
    """
    _, vertex_labels = connected_components(F, n_vertices)
    face_labels = vertex_labels[F[:, 0]]
    _, face_labels = np.unique(face_labels, return_inverse=True)
    return int(face_labels.max()) + 1 if len(F) else 0, face_labels.reshape(-1)


def _nearest_vertices(P, V, F):
    """For each point, the vertex of its nearest triangle closest to its nearest surface point."""
    _, faces, closest = igl.point_mesh_squared_distance(P, V, F)
    corners = F[faces]
    d2 = ((V[corners] - closest[:, None, :]) ** 2).sum(axis=2)
    return corners[np.arange(len(P)), d2.argmin(axis=1)].astype(np.int64)


def _diagonal(V):
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
