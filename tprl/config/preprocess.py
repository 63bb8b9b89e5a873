"""How a scan is pre-processed (:mod:`tprl.preprocess`): :class:`PreprocessConfig`, its defaults and its checks.

The configuration is kept apart from the pre-processing, which needs
pymeshlab, scipy and libigl, so that the study's configuration and the
command line's options (with their defaults in ``--help``) are read without
importing them.  :mod:`tprl.preprocess` exports the same names.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

from ..errors import ConfigError
from . import Option, config_from_dict, config_to_dict, is_bool, option, with_overrides

__all__ = ["KEEP_COMPONENT_MODES", "CROP_METRICS", "MIN_TARGET_VERTICES", "DEFAULT_TARGET_VERTICES", "REMESH_OPTIONS",
           "RAW_OPTION", "NEAR_REFERENCE_DISTANCE", "MIN_FACE_AREA", "RAW_CROP_RADIUS", "CROP_WITHOUT_NOSE",
           "PreprocessConfig", "with_preprocess_overrides"]

KEEP_COMPONENT_MODES = ("landmarks", "largest", "all")
CROP_METRICS = ("geodesic", "euclidean")
#: What the crop does on a mesh without a ``"nose_tip"``: refuse it, or skip the step with a logged line.
CROP_WITHOUT_NOSE = ("raise", "skip")

#: Fewest vertices a remeshing target may ask for.
MIN_TARGET_VERTICES = 100
#: The remeshing target of every face by default (the paper: the same number of points on every face).
DEFAULT_TARGET_VERTICES = 8000
#: The remeshing options, which an override replaces together (see :class:`PreprocessConfig`).
REMESH_OPTIONS = ("remesh", "target_vertices", "target_edge_length")
#: ``close_holes_near`` of :meth:`PreprocessConfig.for_raw_scans`, in mm: the holes within this distance
#: of a reference point or of the level-0 set of the summed potential are filled whatever their size.
NEAR_REFERENCE_DISTANCE = 10.0
#: Smallest area of a usable face scan in mm^2 (a face is about 30,000 mm^2, the area inside the
#: eyes, nose and mouth about 5,000 mm^2): ``min_area`` of :meth:`PreprocessConfig.for_raw_scans`.
MIN_FACE_AREA = 2000.0
#: ``crop_radius`` of :meth:`PreprocessConfig.for_raw_scans`, in mm of geodesic distance from the nose tip:
#: it drops hair, neck and shoulders of a whole capture and keeps the levels of ``alpha=100`` (measured on
#: University of York development scans: 110 mm cut into them, 150 mm kept the border margin within 4 mm
#: of no crop; ``experiments/uoy_diagnosis.py``).
RAW_CROP_RADIUS = 150.0
#: The flat option ``raw`` of a study and of ``tprl describe``: the pre-processing starts from
#: :meth:`PreprocessConfig.for_raw_scans`, the other pre-processing options laid over it.
RAW_OPTION = Option("raw", None, None, False, "bool",
                    "pre-process as raw scans: remove spikes and outliers, fill eye and brow holes, crop to "
                    f"{RAW_CROP_RADIUS:g} mm about the nose tip, upsample coarse scans (PreprocessConfig.for_raw_scans)")


class _DefaultTarget:
    """The default of ``target_vertices``: :data:`DEFAULT_TARGET_VERTICES`, unless remeshing has no vertex target.

    :class:`PreprocessConfig` replaces it by the number (or by None when
    ``remesh`` is False or ``target_edge_length`` is given): a config never holds it.
    """

    __slots__ = ()

    def __repr__(self):
        return f"{DEFAULT_TARGET_VERTICES} (None with target_edge_length or remesh=False)"


_DEFAULT_TARGET = _DefaultTarget()

@dataclass(frozen=True)
class PreprocessConfig:
    """What :func:`tprl.preprocess.preprocess` does to a scan.

    Parameters
    ----------
    clean : bool
        Merge duplicate vertices (identical coordinates), remove duplicate
        faces, zero-area faces and unreferenced vertices.
    repair_non_manifold : bool
        Remove the faces that make an edge non-manifold, then split the
        non-manifold vertices.  Hole filling needs an edge-manifold mesh.
        Also splits the non-manifold vertices that ``remove_outliers`` and
        ``remove_spikes`` leave (two fans left touching at one vertex).
    remove_outliers : float or None
        Remove the vertices that stand off the surface of their neighbours,
        with their faces, as statistical outlier removal does (open3d, PCL)
        but measured on the mesh: the *height* of an interior vertex is its
        distance from the least-squares plane of its one-ring neighbours,
        divided by the ring's root-mean-square radius (so it does not depend
        on the mesh resolution).  A vertex is an outlier when its height is
        above the mean height plus this many standard deviations (e.g. 3; the
        statistics of the step's input, over its interior vertices),
        and also above :data:`~tprl.preprocess.OUTLIER_MIN_HEIGHT` (1, a vertex raised 45
        degrees above its ring: a smooth surface sampled by the mesh stays far
        below it, so a clean mesh loses nothing).  Each round removes only the
        highest vertex of each neighbourhood and then measures again (the
        neighbours of a spike look raised only until it is gone), for at most
        :data:`~tprl.preprocess.MAX_OUTLIER_ROUNDS` rounds.  Border vertices are not judged
        (they have no ring around them): their spikes are found by
        ``remove_spikes``.  This finds spikes whose edges are not long enough
        for ``remove_spikes`` (a vertex pushed 10 mm off a 3 mm mesh).  None
        skips the step.
    remove_spikes : float or None
        Remove every triangle with an edge longer than this many times the
        median edge length of the mesh (a ratio greater than 1, such as 6),
        then the vertices no face uses.  A vertex moved far off the surface
        (a range-sensor spike) has only long edges and goes; so do the long
        triangles bridging a depth jump.  It runs after ``remove_outliers``
        (which removes a spike's tip whole, where cutting its longest
        triangles could leave it on a border) and before ``keep_component``,
        which then drops the fragments it may cut off.  A clean mesh has no
        such edges: the longest edge is at most 3.6 times the median on the
        built-in neutral face, 4.3 on other synthetic subjects, 5.1 on Surrey
        faces; but the synthetic faces with the mouth open (``DI``, ``HA``
        and ``SU`` at high intensity) stretch triangles across it up to 16
        times the median, and lose them.  None skips the step.
    keep_component : {"landmarks", "largest", "all"}
        Which connected component to keep.  ``"landmarks"`` keeps the one that
        holds the reference landmarks (the paper's three points, or every
        landmark if the mesh has none of those); they must all lie on the same
        component.  A mesh without landmarks falls back to ``"largest"``, the
        component of largest area.  ``"all"`` keeps everything.
    close_holes : int or None
        Fill every hole whose boundary has at most this many edges (the size
        unit of MeshLab's *Close Holes* filter: the number of boundary edges
        around the hole).  The outer border of each component (its longest
        boundary loop) is never closed, whatever the size.  None fills no hole
        by this criterion.
    close_holes_diameter : float or None
        Also fill every hole at most this large, in mesh units (mm for a
        face), whatever its number of edges: the same eye hole has 20 boundary
        edges on a coarse scan and 80 on a fine one.  The size of a hole is
        the diameter of the disk of the same area as the convex hull of its
        boundary loop, projected on the loop's least-squares plane: 19 mm for
        an elliptic 30 x 12 mm eye hole, 40 mm for a round 40 mm one (the
        staircase of triangles along a cut adds about 1 mm; the perimeter,
        which it lengthens by a quarter, would not do).  A hole is filled if
        it meets either criterion; the outer border never is.  MeshLab fills
        a hole with a fan of large triangles (edges up to 14 mm in a 30 x 12
        mm hole of a 1.4 mm mesh); the remeshing step makes them like the
        rest of the surface (there 1.6 mm on average, 2.3 at most).  MeshLab's
        own *refine hole* was not used: it costs about 2 s a hole and brings
        the patch no closer to the true surface.  None fills no hole by size;
        the step ``close_holes`` is skipped when both criteria are None.
    close_holes_near : float or None
        Also fill, whatever their size, the holes (never the outer border)
        whose boundary comes within this distance (mesh units, mm; straight
        line) of a reference point or of the level-0 set of the summed
        potential ``U3`` (edge-Dijkstra distances from the three reference
        points, summed; the vertices within :data:`~tprl.preprocess.LEVEL_ZERO_EDGES` mean
        edge lengths of its minimum): the holes that
        would otherwise cut the level-0 set, hold ``C_e`` on their border or
        distort the potentials at their sources (a hole between the eyes and
        the nose of a stereo scan).  The potential is measured again after
        each round of filling (at most :data:`~tprl.preprocess.MAX_NEAR_ROUNDS`), since a
        filled hole moves the minimum.  MeshLab is let fill these holes with
        triangles that cross the surface (``selfintersection=False``) rather
        than leave them partly open.  The triangles added (by this or by the
        other hole criteria) are *synthesized* surface: the result's
        ``FaceMesh.synthesized`` flags the faces of the final mesh that lie
        on them, and the descriptor measures how much of each curve crosses
        them (the curve matchers leave out the curves that mostly do).  The
        step ``close_holes_near`` runs after ``close_holes``; it needs the
        three reference landmarks (without them it does nothing).  None
        skips it.
    min_area : float or None
        Smallest usable scan: after the cleaning steps (up to ``close_holes``),
        a mesh with fewer than :data:`MIN_TARGET_VERTICES` vertices or an area
        below this (mesh units squared; :data:`MIN_FACE_AREA`, 2,000 mm^2,
        in :meth:`for_raw_scans`) is a :class:`~tprl.errors.PreprocessError`
        naming the mesh and what each step removed.  None skips the check.
    remesh : bool
        Remesh with MeshLab's isotropic explicit remeshing.  Without a target
        (``target_vertices=None`` and no ``target_edge_length``) the edge
        length is the mean edge length of the mesh.
    upsample : bool
        Before remeshing to ``target_vertices`` or ``target_edge_length``,
        subdivide a mesh whose mean edge is more than :data:`~tprl.preprocess.UPSAMPLE_RATIO`
        (1.5) times the target edge, with MeshLab's LS3 Loop subdivision
        (smooth, and the closest to the true surface of MeshLab's schemes),
        until the mean edge is at most 1.5 target edges (at most
        :data:`~tprl.preprocess.MAX_UPSAMPLE_ITERATIONS` iterations).  Remeshing reprojects its
        vertices on the surface it is given: a coarse scan gives a faceted
        result, a subdivided one a smooth result.  Remeshing a 2,500-vertex
        remeshing of the built-in face back to 8,000 vertices lands 0.021 mm
        from the original surface on average with it, 0.040 mm without; a
        1,500-vertex bumpy disk remeshed to 6,000 vertices, 0.013 mm from its
        formula with it, 0.045 mm without.  Nothing is done without a
        remeshing target.
    target_vertices : int or None
        Vertex count of the remeshed mesh, met within 5 % (the edge length is
        corrected over a few rounds, aiming at 3 %).  By default
        :data:`DEFAULT_TARGET_VERTICES` (8,000: the paper remeshes every face
        of a study to the same number of points), or None when
        ``target_edge_length`` is given or ``remesh`` is False.
    target_edge_length : float or None
        Edge length of the remeshed mesh, in mesh units.  At most one of
        ``target_vertices`` and ``target_edge_length`` may be given.
    remesh_iterations : int
        Iterations of each remeshing round (5: the study's, half of what
        MeshLab's filter does by default, for speed).
    remesh_check_surface : bool
        Let MeshLab refuse every remeshing operation that would move the
        surface by more than 1 % of the bounding-box diagonal (its
        ``checksurfdist``).  Off by default: the vertices are reprojected onto
        the input surface after every iteration anyway, and the check costs
        about 40 % of the pre-processing.  The remeshed built-in faces are
        identical with and without it; on Surrey faces the two meshes lie
        within 0.15 mm of each other and as close to the input (0.02 mm on
        average).  Turn it on for scans with sharp creases or spikes.
    crop_radius : float or None
        Keep only the faces whose three vertices are within this distance of
        the landmark ``"nose_tip"`` (then the component holding the nose tip).
        None skips the step.
    crop_metric : {"geodesic", "euclidean"}
        How the crop distance is measured: geodesic distance on the surface
        from the vertex nearest to the nose tip, by Dijkstra's algorithm on the
        edges as in the paper (robust on a raw triangulation; it overestimates
        true geodesics by a few percent, so the crop errs on the small side),
        or straight-line distance from the nose tip.
    crop_without_nose : {"raise", "skip"}
        A crop asked of a mesh without a ``"nose_tip"`` landmark: refuse the
        mesh (:class:`~tprl.errors.LandmarkError`), or skip the step and say
        so in its log line (the raw preset's choice: its cleaning also runs
        before the reference points are known).
    landmark_tolerance : float or None
        Largest distance allowed between a landmark and the surface, in mesh
        units (mm for faces).  None means :func:`tprl.mesh.landmark_tolerance`
        of the input mesh (2 % of its bounding-box diagonal, or one mean edge
        length), the rule of every landmark reader.

    Each field's ``help`` (:func:`tprl.config.option`) is its flag's help
    and its TOML key's documentation.

    The remeshing options ``remesh``, ``target_vertices`` and
    ``target_edge_length`` are one choice: an override of any of them
    (:func:`~tprl.preprocess.preprocess`'s keywords, :meth:`for_raw_scans`) replaces the
    three, those not given taking their defaults, so that
    ``preprocess(mesh, config, target_edge_length=1.5)`` or ``remesh=False``
    drops the default vertex count.

    Raises
    ------
    ValueError
        If a value has the wrong type or is out of range.

    Examples
    --------
    >>> PreprocessConfig().remove_spikes is None  # the raw-scan steps are off by default
    True
    >>> PreprocessConfig().target_vertices, PreprocessConfig(target_edge_length=1.5).target_vertices
    (8000, None)
    >>> config = PreprocessConfig.for_raw_scans(target_vertices=8000)
    >>> config.remove_spikes, config.remove_outliers, config.close_holes_diameter, config.upsample
    (6.0, 3.0, 25.0, True)
    >>> config.close_holes_near
    10.0
    """

    clean: bool = option(True, help="merge duplicate vertices, remove duplicate and zero-area faces and "
                                    "unreferenced vertices")
    repair_non_manifold: bool = option(True, help="remove the faces on non-manifold edges, split non-manifold "
                                                  "vertices")
    remove_outliers: float | None = option(None, help="remove the vertices standing off the plane of their ring by "
                                                      "more than the mean height plus this many standard deviations "
                                                      "(e.g. 3; default: not)")
    remove_spikes: float | None = option(None, help="remove the triangles with an edge longer than this many median "
                                                    "edges (e.g. 6; default: not)")
    keep_component: str = option("landmarks", choices=KEEP_COMPONENT_MODES,
                                 help="the connected component kept: the landmarks', the largest, or all")
    close_holes: int | None = option(30, help="fill the holes of at most this many boundary edges")
    close_holes_diameter: float | None = option(None, help="also fill the holes at most this large, in mm "
                                                           "(default: by edges only)")
    close_holes_near: float | None = option(None, help="also fill, whatever their size, the holes within this "
                                                       "distance (mm) of a reference point or of the level-0 set "
                                                       "of the summed potential (default: not)")
    min_area: float | None = option(None, help="refuse a cleaned scan smaller than this, in mm^2 (default: no check)")
    remesh: bool = option(True, help="remesh isotropically", flag_help="do not remesh (no remeshing target)")
    upsample: bool = option(False, help="subdivide a scan much coarser than the remeshing target first")
    target_vertices: int | None = option(_DEFAULT_TARGET, default_text=str(DEFAULT_TARGET_VERTICES),
                                         help="remesh every face to this many vertices (within 5%)")
    target_edge_length: float | None = option(None, help="remesh to this edge length in mm instead of a vertex "
                                                         "count")
    remesh_iterations: int = option(5, help="iterations of each isotropic remeshing round")
    remesh_check_surface: bool = option(False, help="let MeshLab refuse remeshing moves that leave the surface")
    crop_radius: float | None = option(None, help="keep the surface within this distance of the nose tip, in mm "
                                                  "(default: no crop)")
    crop_metric: str = option("geodesic", choices=CROP_METRICS, help="how the crop distance is measured")
    crop_without_nose: str = option("raise", choices=CROP_WITHOUT_NOSE,
                                    help="a crop of a mesh without a nose tip: refuse it, or skip the step")
    landmark_tolerance: float | None = option(None, help="largest landmark distance from the surface, in mm "
                                                         "(default: 2% of the bounding-box diagonal, or one mean edge)")

    def __post_init__(self):
        for name in ("clean", "repair_non_manifold", "remesh", "upsample", "remesh_check_surface"):
            value = getattr(self, name)
            if not is_bool(value):
                raise ConfigError(f"{name} must be True or False, got {value!r}")
            object.__setattr__(self, name, bool(value))
        if self.target_vertices is _DEFAULT_TARGET:
            object.__setattr__(self, "target_vertices", DEFAULT_TARGET_VERTICES
                               if self.remesh and self.target_edge_length is None else None)
        if self.keep_component not in KEEP_COMPONENT_MODES:
            raise ConfigError(
                f"keep_component must be one of {KEEP_COMPONENT_MODES}, got {self.keep_component!r}"
            )
        if self.crop_metric not in CROP_METRICS:
            raise ConfigError(f"crop_metric must be one of {CROP_METRICS}, got {self.crop_metric!r}")
        if self.crop_without_nose not in CROP_WITHOUT_NOSE:
            raise ConfigError(
                f"crop_without_nose must be one of {CROP_WITHOUT_NOSE}, got {self.crop_without_nose!r}"
            )
        if self.close_holes is not None:
            object.__setattr__(self, "close_holes", _integer("close_holes", self.close_holes, minimum=3))
        if self.target_vertices is not None:
            object.__setattr__(
                self, "target_vertices", _integer("target_vertices", self.target_vertices, minimum=1)
            )
        object.__setattr__(
            self, "remesh_iterations", _integer("remesh_iterations", self.remesh_iterations, minimum=1)
        )
        for name in ("target_edge_length", "crop_radius", "remove_outliers", "close_holes_diameter",
                     "close_holes_near", "min_area"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.remove_spikes is not None:
            ratio = _positive("remove_spikes", self.remove_spikes)
            if ratio <= 1.0:
                raise ConfigError(
                    f"remove_spikes must be a ratio to the median edge length greater than 1 "
                    f"(such as 6), got {self.remove_spikes!r}"
                )
            object.__setattr__(self, "remove_spikes", ratio)
        if self.landmark_tolerance is not None:
            object.__setattr__(
                self,
                "landmark_tolerance",
                _positive("landmark_tolerance", self.landmark_tolerance, allow_zero=True),
            )
        if self.target_vertices is not None and self.target_edge_length is not None:
            raise ConfigError(
                "give at most one of target_vertices and target_edge_length, got "
                f"target_vertices={self.target_vertices!r} and "
                f"target_edge_length={self.target_edge_length!r}"
            )
        if not self.remesh and (self.target_vertices is not None or self.target_edge_length is not None):
            which = "target_vertices" if self.target_vertices is not None else "target_edge_length"
            raise ConfigError(f"{which}={getattr(self, which)!r} is set but remesh is False")

    @classmethod
    def for_raw_scans(cls, **overrides) -> "PreprocessConfig":
        """The configuration for raw scans: spikes, outliers and eye holes removed, coarse scans subdivided.

        Parameters
        ----------
        **overrides
            Fields to set differently from the preset, e.g.
            ``PreprocessConfig.for_raw_scans(target_vertices=8000)``.

        Returns
        -------
        PreprocessConfig
            The defaults with ``remove_spikes=6.0``, ``remove_outliers=3.0``,
            ``close_holes_diameter=25.0`` (mm: an eye hole of about 30 x 12 mm
            is 19 mm across), ``close_holes_near`` =
            :data:`NEAR_REFERENCE_DISTANCE` (10 mm), ``upsample=True``, ``min_area`` =
            :data:`MIN_FACE_AREA` (2,000 mm^2) and a geodesic crop of
            ``crop_radius`` = :data:`RAW_CROP_RADIUS` (150 mm) about the nose
            tip, skipped on a mesh without one (``crop_without_nose="skip"``).
            Their cleaning steps remove
            no vertex from the built-in synthetic face nor from Surrey faces
            (but the Surrey model's open mouth, 18 mm across, is a hole it
            fills; and see ``remove_spikes`` on synthetic faces with the
            mouth open).

        Raises
        ------
        TypeError
            If an override is not a configuration field.
        ValueError
            If an override has a bad value.
        """
        preset = cls(remove_spikes=6.0, remove_outliers=3.0, close_holes_diameter=25.0,
                     close_holes_near=NEAR_REFERENCE_DISTANCE, upsample=True, min_area=MIN_FACE_AREA,
                     crop_radius=RAW_CROP_RADIUS, crop_without_nose="skip")
        return with_preprocess_overrides(preset, overrides)

    def to_dict(self) -> dict:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> "PreprocessConfig":
        return config_from_dict(cls, d, what="pre-processing")


def with_preprocess_overrides(config, overrides: dict) -> PreprocessConfig:
    """``config`` (or the defaults, for None) with ``overrides``; the remeshing options are replaced together.

    Raises
    ------
    TypeError
        If ``config`` is not a PreprocessConfig, or an override is not a configuration field.
    ValueError
        If an override has a bad value.
    """
    if any(name in overrides for name in REMESH_OPTIONS):
        defaults = {f.name: f.default for f in dataclasses.fields(PreprocessConfig) if f.name in REMESH_OPTIONS}
        overrides = {**defaults, **overrides}
    return with_overrides(PreprocessConfig, config, overrides, what="pre-processing")


def _integer(name, value, *, minimum):
    """``value`` as an int >= ``minimum`` (integral floats are accepted)."""
    if is_bool(value) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if not float(value).is_integer():
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} must be at least {minimum}, got {value!r}")
    return int(value)


def _positive(name, value, *, allow_zero=False):
    """``value`` as a finite float > 0 (or >= 0)."""
    if is_bool(value) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise ConfigError(f"{name} must be a finite {kind} number, got {value!r}")
    return value
