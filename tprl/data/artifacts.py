"""Scanner artifacts for generated faces: holes, spikes, a coarse resampling, noise, a pose.

A real 3D scan is never the clean, cropped, frontal surface a face model
gives: the range sensor adds noise along the surface normal or along its
viewing direction, specular or dark spots (eyes, eyebrows, nostrils) leave
holes, a stereo scanner samples the surface on its own coarse grid and leaves
spikes, hair or a hand shows up as a separate piece, the border of the scan is
jagged, and the head is turned.  :class:`Artifacts` says which of these to
add (:meth:`Artifacts.raw` is a realistic combination); :func:`apply_artifacts`
adds them to a :class:`~tprl.mesh.FaceMesh`, seeded by the generator it is
given, so that a population with artifacts is as reproducible as one without.

The steps, in the order :func:`apply_artifacts` runs them (each only if asked):

1. :func:`ragged_border` -- remove the triangles of a random, jagged band along
   the outer border;
2. :func:`punch_holes` -- remove the triangles within a small radius of a few
   random interior points;
3. :func:`eye_holes` -- remove the triangles inside an ellipse over each eye
   opening (the dark, specular eyeball);
4. :func:`brow_holes` -- remove a few small discs along each brow (hair);
5. :func:`detached_fragment` -- add a small curved patch beside the face, not
   connected to it;
6. :func:`range_resample` -- sample the surface again as a range image seen
   from the viewer (+z), on a regular grid of about the asked number of points;
7. :func:`add_spikes` -- move a few vertices far off the surface along their
   normal;
8. :func:`surface_noise` -- move every vertex along its normal by a Gaussian
   amount;
9. :func:`depth_noise` -- move every vertex along the viewing direction (z) by
   a Gaussian amount;
10. :func:`random_pose` -- rotate the whole scan about the origin and translate it.

Landmarks (and an annotation array, for sources that have one) are carried
along: a landmark that sits on a vertex stays on that vertex, and no step
removes the surface around a landmark.  Two exceptions: an annotation point
inside an eye hole (BU-3DFE's eyelid points) moves to the nearest remaining
vertex, on the hole's border; and after :func:`range_resample` no point can
stay on a vertex: each moves to the nearest point of the new surface and from
then on is a surface point (a triangle and barycentric coordinates), moved
with that triangle by the later steps.  Every function here takes and returns
plain arrays (``V`` float64 (n, 3), ``F`` int64 (m, 3)) and never modifies its
inputs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from ..errors import ConfigError, ConfigTypeError, MissingLandmarkError, TprlError
from ..geodesics import locate_on_surface
from ..io.rangegrid import grid_mesh
from ..mesh import (FaceMesh, barycentric_coordinates, boundary_edges, compact, connected_components, mean_edge_length,
                    mesh_edges)

__all__ = [
    "Artifacts",
    "apply_artifacts",
    "surface_noise",
    "displace_on_surface",
    "check_sigma",
    "depth_noise",
    "punch_holes",
    "eye_holes",
    "brow_holes",
    "ragged_border",
    "detached_fragment",
    "range_resample",
    "add_spikes",
    "random_pose",
]

#: Smallest distance (mm) kept between a hole, the ragged band or the fragment and a landmark.
LANDMARK_CLEARANCE = 3.0

#: Smallest target vertex count of :func:`range_resample` (a coarser grid is not a face any more).
MIN_RESAMPLE = 200

# An (83, 3) annotation is in BU-3DFE's order (tprl.data.synthetic.ANNOTATION_GROUPS):
# each eye a loop of 8 rows from the inner corner (0, 8) to the outer corner (4, 12), each
# brow a loop of 10 rows.  Rows 0-7 and 16-25 are the subject's right eye and brow.
_BU3DFE_ROWS = 83
_EYE_ROWS = ((0, 8), (8, 16))
_BROW_ROWS = ((16, 26), (26, 36))
_EYE_CORNER_NAMES = (("right_eye_inner", "right_eye_outer"), ("left_eye_inner", "left_eye_outer"))
_EYELID_ROWS = (1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15)


@dataclass(frozen=True)
class Artifacts:
    """Which scanner artifacts to add to a generated face (all off by default).

    Parameters
    ----------
    noise : float
        Standard deviation (mm) of Gaussian noise along each vertex normal.
    holes : int
        Number of small holes punched at random interior points.
    hole_radius : float
        Radius (mm) of each hole.
    fragment : bool
        Add one small detached patch of surface beside the face.
    ragged : float
        Depth (mm) of the jagged band removed along the outer border; 0 keeps
        the smooth border.
    rotation : float
        Largest rotation (degrees) of the random pose, about a random axis
        through the origin.
    translation : float
        Largest translation (mm) of the random pose, in a random direction.
    spikes : int
        Number of vertices moved 5-25 mm (and at least four mean edge
        lengths) off the surface along their normal; they stay connected,
        so their edges are abnormally long.
    eye_holes : bool
        Remove the surface over each eye opening.
    brow_holes : bool
        Punch a few small holes (radius 2-4 mm) along each brow.
    resample : int
        Sample the surface again as a range image of about this many
        vertices (0: keep the mesh; otherwise at least 200).
    depth_noise : float
        Standard deviation (mm) of Gaussian noise along the viewing
        direction z, applied before the pose.

    Examples
    --------
    >>> Artifacts(noise=0.2, holes=3).enabled
    True
    >>> Artifacts.from_mapping({"noise": 0.2, "resample": 3000}).resample
    3000
    >>> Artifacts.raw().eye_holes, Artifacts.raw(rotation=0).rotation
    (True, 0.0)
    """

    noise: float = 0.0
    holes: int = 0
    hole_radius: float = 3.0
    fragment: bool = False
    ragged: float = 0.0
    rotation: float = 0.0
    translation: float = 0.0
    spikes: int = 0
    eye_holes: bool = False
    brow_holes: bool = False
    resample: int = 0
    depth_noise: float = 0.0

    def __post_init__(self):
        for name in ("noise", "hole_radius", "ragged", "rotation", "translation", "depth_noise"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ConfigTypeError(f"Artifacts.{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"Artifacts.{name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.hole_radius == 0:
            raise ConfigError("Artifacts.hole_radius must be > 0, got 0")
        if self.rotation > 180:
            raise ConfigError(f"Artifacts.rotation is in degrees and must be at most 180, got {self.rotation!r}")
        for name in ("holes", "spikes", "resample"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigTypeError(f"Artifacts.{name} must be an integer count, got {value!r}")
            if value < 0:
                raise ConfigError(f"Artifacts.{name} must be >= 0, got {value}")
            object.__setattr__(self, name, int(value))
        if 0 < self.resample < MIN_RESAMPLE:
            raise ConfigError(
                f"Artifacts.resample must be 0 (off) or a vertex count >= {MIN_RESAMPLE}, got {self.resample}"
            )
        for name in ("fragment", "eye_holes", "brow_holes"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ConfigTypeError(f"Artifacts.{name} must be True or False, got {value!r}")
            object.__setattr__(self, name, bool(value))

    @property
    def enabled(self) -> bool:
        """Whether any artifact is switched on."""
        return any(getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "hole_radius")

    @classmethod
    def raw(cls, **changes) -> "Artifacts":
        """What a raw stereo scan looks like: holes at the eyes and brows, a coarse grid, spikes, any pose.

        Parameters
        ----------
        **changes
            Fields to set differently from the preset (e.g. ``rotation=0``).

        Returns
        -------
        Artifacts
            8 spikes, eye and brow holes, about 3,000 vertices, 0.2 mm depth
            noise, a detached fragment, a 6 mm ragged border, any rotation
            and up to 50 mm of translation; no normal noise.
        """
        preset = cls(spikes=8, eye_holes=True, brow_holes=True, resample=3000, depth_noise=0.2,
                     fragment=True, ragged=6.0, rotation=180.0, translation=50.0)
        return dataclasses.replace(preset, **changes)

    @classmethod
    def from_mapping(cls, values: Mapping[str, object]) -> "Artifacts":
        """Build from a mapping (a TOML table, CLI options); unknown keys are an error."""
        if not isinstance(values, Mapping):
            raise ConfigTypeError(f"artifacts must be a mapping of option to value, got {type(values).__name__}")
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"unknown artifact option {unknown[0]!r}; known options: {', '.join(known)}")
        return cls(**values)

    @classmethod
    def coerce(cls, value) -> "Artifacts":
        """``None`` (no artifacts), an :class:`Artifacts` or a mapping, as an :class:`Artifacts`."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            return cls.from_mapping(value)
        raise ConfigTypeError(f"artifacts must be None, an Artifacts or a mapping, got {type(value).__name__}")


def apply_artifacts(mesh: FaceMesh, artifacts: Artifacts, rng: np.random.Generator, *, annotation=None):
    """Add the artifacts ``artifacts`` asks for to a face mesh.

    Parameters
    ----------
    mesh : FaceMesh
        The clean face, frontal (looking along +z); its landmarks are carried along.
    artifacts : Artifacts
        What to add.
    rng : numpy.random.Generator
        The only source of randomness: the same generator state gives the same result.
    annotation : (k, 3) array_like of float, optional
        More points to carry along like the landmarks (a database's own
        landmark array).  An (83, 3) one is taken to be in BU-3DFE's order
        and locates the eyes and brows for ``eye_holes`` and ``brow_holes``.

    Returns
    -------
    mesh : FaceMesh
        A new mesh, with the same name and landmarks moved with the surface.
    annotation : (k, 3) float64 or None
        The annotation moved the same way, or None if none was given.

    Raises
    ------
    MissingLandmarkError
        If ``eye_holes`` or ``brow_holes`` is asked for without an (83, 3)
        annotation and the mesh lacks an eye corner landmark.
    TprlError
        If the asked holes or spikes do not fit on the surface.

    Notes
    -----
    A landmark is tracked through its nearest vertex (and its offset from
    it), so a landmark on a vertex stays exactly on that vertex.  Holes, the
    ragged band and the fragment keep :data:`LANDMARK_CLEARANCE` mm away from
    every landmark and annotation point, except that an annotation point
    inside an eye hole (an eyelid point) moves to the nearest remaining
    vertex; when a resampling follows, the eye holes keep one more grid
    step from the landmarks, as the new grid's rim may come that much
    closer.  After ``resample`` the points are no longer vertices: each moves
    to the nearest point of the resampled surface and is then carried by its
    triangle (barycentric coordinates), so it stays on the surface through
    the spikes (which keep clear of it) and the noise.
    """
    if not isinstance(artifacts, Artifacts):
        raise TypeError(f"artifacts must be an Artifacts, got {type(artifacts).__name__}")
    names = list(mesh.landmarks)
    points = [mesh.landmarks[n] for n in names]
    n_marks = len(points)
    if annotation is not None:
        annotation = np.asarray(annotation, dtype=np.float64)
        if annotation.ndim != 2 or annotation.shape[1] != 3:
            raise ValueError(f"annotation must have shape (k, 3), got {annotation.shape}")
        points.extend(annotation)
    tracked = np.array(points, dtype=np.float64).reshape(-1, 3)
    V, F = mesh.V, mesh.F
    if len(tracked):
        _, index = cKDTree(V).query(tracked)
        index = index.astype(np.int64)
        offset = tracked - V[index]
    else:
        index = np.zeros(0, dtype=np.int64)
        offset = np.zeros((0, 3))
    carrier = bary = None  # set by the resampling: the triangle and barycentric coordinates of each point

    if artifacts.eye_holes or artifacts.brow_holes:
        eyes = _eye_outlines(mesh, annotation)
    if artifacts.ragged:
        F = ragged_border(V, F, artifacts.ragged, rng, protect=tracked)
    if artifacts.holes:
        F = punch_holes(V, F, artifacts.holes, artifacts.hole_radius, rng, protect=tracked)
    if artifacts.ragged or artifacts.holes:
        V, F, index = _compact_tracked(V, F, index, names, mesh.name)
    if artifacts.fragment:
        V, F = detached_fragment(V, F, rng)
    if artifacts.eye_holes:
        lids = np.zeros(len(tracked), dtype=bool)  # the eyelid points of a BU-3DFE annotation may go
        if annotation is not None and len(annotation) == _BU3DFE_ROWS:
            lids[n_marks + np.array(_EYELID_ROWS)] = True
        # a resampling moves the rim by up to a grid step: keep that much more round the landmarks
        clearance = LANDMARK_CLEARANCE + (_grid_spacing(V, F, artifacts.resample) if artifacts.resample else 0.0)
        F = eye_holes(V, F, eyes, rng, protect=tracked[~lids], clearance=clearance)
    if artifacts.brow_holes:
        F = brow_holes(V, F, _brow_lines(V, F, eyes, annotation), rng, protect=tracked)
    if artifacts.eye_holes or artifacts.brow_holes:
        V, F, index = _compact_tracked(V, F, index, names, mesh.name, annotation_may_go=True)
        lost = np.flatnonzero(index < 0)
        if len(lost):  # eyelid points inside an eye hole: onto the nearest vertex, on the hole's border
            index[lost] = cKDTree(V).query(tracked[lost])[1]
            offset[lost] = 0.0
    if artifacts.resample:
        current = V[index] + offset
        V, F = range_resample(V, F, artifacts.resample, rng)
        carrier, bary = np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        if len(current):  # each point onto the nearest point of the new surface
            _, carrier, closest = igl.point_mesh_squared_distance(current, V, F)
            carrier = carrier.astype(np.int64)
            bary = barycentric_coordinates(closest, *(V[F[carrier, k]] for k in range(3)))
    if artifacts.spikes:
        if bary is None:
            keep = V[index]
        else:  # the points and every corner of the triangles that carry them
            keep = np.vstack([_carried(V, F, carrier, bary), V[F[carrier]].reshape(-1, 3)])
        V = add_spikes(V, F, artifacts.spikes, rng, protect=keep)
    if artifacts.noise:
        V = surface_noise(V, F, artifacts.noise, rng)
    if artifacts.depth_noise:
        V = depth_noise(V, artifacts.depth_noise, rng)
    moved = V[index] + offset if bary is None else _carried(V, F, carrier, bary)
    if artifacts.rotation or artifacts.translation:
        R, t = random_pose(rng, max_rotation=artifacts.rotation, max_translation=artifacts.translation)
        V = V @ R.T + t
        moved = moved @ R.T + t
    landmarks = {name: moved[i] for i, name in enumerate(names)}
    out = FaceMesh(V, F, landmarks, mesh.name)
    return out, (moved[n_marks:].copy() if annotation is not None else None)


def surface_noise(V, F, sigma: float, rng: np.random.Generator):
    """Move each vertex along its normal by an independent ``N(0, sigma^2)`` amount.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    sigma : float
        Standard deviation in the units of ``V`` (mm).
    rng : numpy.random.Generator

    Returns
    -------
    V : (n, 3) float64
        New vertex positions; the RMS displacement is ``sigma``.
    """
    N = igl.per_vertex_normals(V, F)
    N = np.nan_to_num(N)  # unreferenced vertices have no normal: they do not move
    return V + N * (sigma * rng.standard_normal(len(V)))[:, None]


def _tangent_basis(normals):
    """Two unit vectors spanning the plane normal to each of ``normals`` (k, 3), chosen deterministically."""
    helper = np.where(np.abs(normals[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = helper - np.sum(helper * normals, axis=1, keepdims=True) * normals
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normals, e1)


def _surface_normals(V, F, located):
    """The area-weighted vertex normals interpolated at located points (the face normal where they vanish)."""
    N = np.nan_to_num(igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA))
    n = np.einsum("ij,ijk->ik", located.barycentric, N[F[located.faces]])
    tri = V[F[located.faces]]
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    weak = np.linalg.norm(n, axis=1) < 1e-8
    n[weak] = face_normal[weak]
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def displace_on_surface(mesh: FaceMesh, point, sigma: float, rng: np.random.Generator):
    """A random displacement of a point along the surface, of standard deviation ``sigma`` per direction.

    The rule: the point's closest surface point ``p`` is moved by
    ``sigma * (z1 * e1 + z2 * e2)``, with ``z1, z2`` independent standard
    normal draws and ``(e1, e2)`` an orthonormal basis of the tangent plane at
    ``p`` (normal to the area-weighted vertex normals interpolated at ``p``);
    the moved point is then projected back onto the surface (its closest
    point, libigl's ``point_mesh_squared_distance``).  On a plane the offset
    is an isotropic 2-D Gaussian, so its mean length is
    ``sigma * sqrt(pi / 2)``; on a curved face it is close to that for sigma
    small against the curvature radii.

    Parameters
    ----------
    mesh : FaceMesh
    point : (3,) or (k, 3) float64
        A point (or points, each moved independently) on or near the surface.
    sigma : float
        Standard deviation (mm) of the offset along each tangent direction.
    rng : numpy.random.Generator
        Two standard normal draws per point are taken from it whatever
        ``sigma`` is (0 included), so the draws do not depend on sigma.

    Returns
    -------
    (3,) or (k, 3) float64
        Points on the surface.  With ``sigma = 0``: the input point itself.

    Raises
    ------
    ValueError
        On a negative or non-finite sigma, or a point of the wrong shape.
    LandmarkError
        If sigma > 0 and a point lies farther from the surface than 2 % of
        the mesh's bounding-box diagonal.

    Examples
    --------
    >>> from tprl.surfaces import flat_disk
    >>> V, F = flat_disk(50.0, n_vertices=2000)
    >>> p = displace_on_surface(FaceMesh(V, F), [0.0, 0.0, 0.0], 2.0, np.random.default_rng(0))
    >>> p.shape, bool(abs(p[2]) < 1e-12)
    ((3,), True)
    """
    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
    P = np.asarray(point, dtype=np.float64)
    single = P.shape == (3,)
    if single:
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"point must have shape (3,) or (k, 3), got {np.shape(point)}")
    if not np.isfinite(P).all():
        raise ValueError("point holds NaN or infinite coordinates")
    sigma = check_sigma("sigma", sigma)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    moved = _displace(mesh.V, mesh.F, P, sigma, rng)
    return moved[0] if single else moved


def check_sigma(name, value) -> float:
    """``value`` as a float number of mm >= 0 (``name`` says which option it is in the errors)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigTypeError(f"{name} must be a number of mm, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"{name} must be a finite number of mm >= 0, got {value!r}")
    return float(value)


def _displace(V, F, P, sigma, rng):
    """:func:`displace_on_surface` on trusted arrays."""
    Z = rng.standard_normal((len(P), 2))
    if sigma == 0:
        return P.copy()
    located = locate_on_surface(V, F, P, name="points")
    e1, e2 = _tangent_basis(_surface_normals(V, F, located))
    offset = sigma * (Z[:, [0]] * e1 + Z[:, [1]] * e2)
    return igl.point_mesh_squared_distance(located.points + offset, V, F)[2]


def punch_holes(V, F, count: int, radius: float, rng: np.random.Generator, *, protect=None):
    """Remove the triangles within ``radius`` of ``count`` random interior points.

    The centres are vertices at least ``radius`` plus three mean edge lengths
    from the border and from each other's holes, and ``radius`` plus
    :data:`LANDMARK_CLEARANCE` from every point of ``protect``, so each hole is
    a new boundary loop of its own.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    count : int
        Number of holes.
    radius : float
        Radius of each hole (mm), measured in space from its centre vertex.
    rng : numpy.random.Generator
    protect : (k, 3) array_like of float, optional
        Points (landmarks) the holes keep away from.

    Returns
    -------
    F : (m', 3) int64
        The remaining triangles (vertices are not renumbered).

    Raises
    ------
    TprlError
        If fewer than ``count`` holes fit on the surface.
    """
    edge = mean_edge_length(V, F)
    used = np.unique(F)
    border = np.unique(boundary_edges(F))
    far_border = cKDTree(V[border]).query(V[used])[0] > radius + 3 * edge if len(border) else np.ones(len(used), bool)
    candidates = used[far_border]
    if protect is not None and len(protect):
        far_marks = cKDTree(np.asarray(protect, dtype=np.float64)).query(V[candidates])[0] > radius + LANDMARK_CLEARANCE
        candidates = candidates[far_marks]
    candidates = candidates[rng.permutation(len(candidates))]
    centres = []
    for c in candidates:
        if all(np.linalg.norm(V[c] - V[o]) > 2 * radius + 3 * edge for o in centres):
            centres.append(c)
            if len(centres) == count:
                break
    if len(centres) < count:
        raise TprlError(f"only {len(centres)} holes of radius {radius} mm fit on the surface, {count} were asked for")
    inside = cKDTree(V[centres]).query(V)[0] <= radius
    return _remove_bow_ties(V, np.ascontiguousarray(F[~inside[F].any(axis=1)]))


def ragged_border(V, F, depth: float, rng: np.random.Generator, *, protect=None):
    """Remove a jagged band of surface along the outer border, as a scanner leaves it.

    A vertex goes when its distance to the border is below ``depth`` times a
    random field (a smooth random wave plus a per-vertex jitter) and it is
    connected to the border through other vertices that go, so the band eats
    in from the border and never leaves holes inside.  Then only the largest
    connected piece is kept, and vertices where two pieces of border touch
    (bow ties) are cut away.  Nothing within :data:`LANDMARK_CLEARANCE` mm of a
    point of ``protect`` is removed.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    depth : float
        Largest depth (mm) of the band.
    rng : numpy.random.Generator
    protect : (k, 3) array_like of float, optional

    Returns
    -------
    F : (m', 3) int64
        The remaining triangles (vertices are not renumbered).
    """
    border = _outer_border(F)
    if len(border) == 0:
        return F.copy()
    distance = cKDTree(V[border]).query(V)[0]
    # smooth random wave: a few random plane waves of wavelength 15-60 mm, in [0, 1]
    wave = np.zeros(len(V))
    for _ in range(4):
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        wavelength = rng.uniform(15.0, 60.0)
        wave += np.cos(2 * np.pi * V @ direction / wavelength + rng.uniform(0, 2 * np.pi))
    level = 0.5 + wave / 8.0
    threshold = depth * np.clip(0.75 * level + 0.35 * rng.random(len(V)), 0.0, 1.0)
    candidate = distance < threshold
    if protect is not None and len(protect):
        candidate &= cKDTree(np.asarray(protect, dtype=np.float64)).query(V)[0] > LANDMARK_CLEARANCE
    # keep only the candidates connected to the border through candidates
    E = mesh_edges(F)
    E = E[candidate[E[:, 0]] & candidate[E[:, 1]]]
    graph = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    _, label = csgraph.connected_components(graph, directed=False)
    reaching = np.unique(label[border[candidate[border]]])
    removed = candidate & np.isin(label, reaching)
    F = F[~removed[F].any(axis=1)]
    return _remove_bow_ties(V, _largest_piece(V, F))


def detached_fragment(V, F, rng: np.random.Generator, *, size: float = 14.0, gap: float = 8.0):
    """Append a small curved patch of surface beside the face, connected to nothing.

    The patch (``size`` mm across, with the face's mean edge length) is placed
    ``gap`` mm beyond a random point of the outer border, facing the viewer
    (+z) with a random tilt: what hair, a collar or a hand leave in a scan.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    rng : numpy.random.Generator
    size : float
        Width of the patch (mm).
    gap : float
        Distance (mm) from the border to the patch's nearest edge.

    Returns
    -------
    V : (n + p, 3) float64
    F : (m + q, 3) int64
        The face's arrays followed by the patch's.
    """
    edge = mean_edge_length(V, F)
    border = _outer_border(F)
    used = np.unique(F)
    centre = V[used].mean(axis=0)
    anchor = V[border[rng.integers(len(border))]] if len(border) else V[used].max(axis=0)
    outward = anchor - centre
    outward[2] = 0.0
    outward /= max(np.linalg.norm(outward), 1e-12)
    k = max(3, int(round(size / edge)) + 1)
    u = np.linspace(-size / 2, size / 2, k)
    gx, gy = np.meshgrid(u, u)
    bend = rng.uniform(-0.02, 0.02)
    patch = np.stack([gx.ravel(), gy.ravel(), bend * (gx.ravel() ** 2 + gy.ravel() ** 2)], axis=1)
    tilt = np.deg2rad(rng.uniform(-30, 30, size=2))
    cx, sx, cy, sy = math.cos(tilt[0]), math.sin(tilt[0]), math.cos(tilt[1]), math.sin(tilt[1])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    patch = patch @ (Ry @ Rx).T + anchor + outward * (gap + size * 0.75)
    grid = np.arange(k * k).reshape(k, k)
    a, b, c, d = grid[:-1, :-1].ravel(), grid[:-1, 1:].ravel(), grid[1:, :-1].ravel(), grid[1:, 1:].ravel()
    patch_faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]) + len(V)
    V = np.ascontiguousarray(np.vstack([V, patch]))
    return V, np.ascontiguousarray(np.vstack([F, patch_faces]), dtype=np.int64)


def random_pose(rng: np.random.Generator, *, max_rotation: float, max_translation: float):
    """A random rigid motion: rotation about a uniform random axis, then a translation.

    Parameters
    ----------
    rng : numpy.random.Generator
    max_rotation : float
        The angle is uniform in ``[0, max_rotation]`` degrees.
    max_translation : float
        The translation has a uniform random direction and a length uniform in
        ``[0, max_translation]`` (mm).

    Returns
    -------
    R : (3, 3) float64
        Rotation matrix (``det R = 1``); a point ``p`` goes to ``R @ p + t``.
    t : (3,) float64
    """
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(0.0, max_rotation))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    t = direction * rng.uniform(0.0, max_translation)
    return R, t


def eye_holes(V, F, eyes, rng: np.random.Generator, *, protect=None, clearance: float = LANDMARK_CLEARANCE):
    """Remove the surface over each eye opening, as a dark or specular eyeball leaves it.

    Each hole is an ellipse in the plane of the surface round the eye
    (normal to the mean normal of the triangles within ``d / 2`` of the
    midpoint of the corners, ``d`` the corner distance).  Its semi-axis along
    the eye is ``d`` times a random 0.35-0.45.  Given only the corners, it is
    centred on their midpoint with a semi-axis across of ``d`` times a random
    0.20-0.30; given the eye's outline, it is centred half-way between the
    upper and the lower lid and reaches a random 0.9-1.2 times the lid to
    lid half-height (at most ``0.3 d``).  A triangle goes when one of its
    vertices is inside an ellipse (and within ``d / 2`` of its plane) and
    none is within ``clearance`` of a point of ``protect``: the corners
    survive with their surroundings, the hole covers the eyeball.
    Vertices where two pieces of border then touch (bow ties) are cut away.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    eyes : sequence of (k, 3) array_like of float
        Each eye's outline: its inner and outer corner (``k = 2``), or a loop
        from the inner corner over the upper lid to the outer corner (row
        ``k / 2``) and back under the lower lid (BU-3DFE's 8 points).
    rng : numpy.random.Generator
    protect : (p, 3) array_like of float, optional
        Points (landmarks) the holes keep away from.
    clearance : float
        Distance (mm) from ``protect`` within which no triangle is removed;
        :data:`LANDMARK_CLEARANCE` by default.

    Returns
    -------
    F : (m', 3) int64
        The remaining triangles (vertices are not renumbered).

    Raises
    ------
    TprlError
        If no triangle lies inside an eye's ellipse (a mesh too coarse there).
    """
    normals = np.nan_to_num(igl.per_face_normals(V, F, np.zeros(3)))
    areas = igl.doublearea(V, F)
    centroids = V[F].mean(axis=1)
    removed = np.zeros(len(V), dtype=bool)
    for outline in eyes:
        outline = np.asarray(outline, dtype=np.float64).reshape(-1, 3)
        if len(outline) < 2 or len(outline) % 2:
            raise ValueError(f"an eye's outline must have an even number >= 2 of points, got {len(outline)}")
        inner, outer = outline[0], outline[len(outline) // 2]
        centre, d = (inner + outer) / 2, float(np.linalg.norm(outer - inner))
        near = np.linalg.norm(centroids - centre, axis=1) < d / 2
        n = (normals[near] * areas[near, None]).sum(axis=0)
        n = n / max(np.linalg.norm(n), 1e-12)
        u = (outer - inner) - ((outer - inner) @ n) * n
        u /= max(np.linalg.norm(u), 1e-12)
        w = np.cross(n, u)
        a = d * rng.uniform(0.35, 0.45)
        if len(outline) > 2:
            across = (outline - centre) @ w
            centre = centre + w * (across.max() + across.min()) / 2
            b = min(0.3 * d, rng.uniform(0.9, 1.2) * (across.max() - across.min()) / 2)
        else:
            b = d * rng.uniform(0.20, 0.30)
        X = V - centre
        inside = ((X @ u / a) ** 2 + (X @ w / b) ** 2 <= 1.0) & (np.abs(X @ n) <= d / 2)
        if not inside[F].any():
            raise TprlError(f"no surface inside the eye hole at {np.round(centre, 1).tolist()}")
        removed |= inside
    gone = removed[F].any(axis=1)
    if protect is not None and len(protect):
        kept = cKDTree(np.asarray(protect, dtype=np.float64).reshape(-1, 3)).query(V)[0] <= clearance
        gone &= ~kept[F].any(axis=1)
    return _remove_bow_ties(V, np.ascontiguousarray(F[~gone]))


def brow_holes(V, F, brows, rng: np.random.Generator, *, per_brow: int = 3, radius=(2.0, 4.0),
               protect=None):
    """Punch a few small holes along each brow, as the hair of the eyebrows leaves them.

    For each brow, up to ``per_brow`` holes of a random radius in
    ``radius`` are centred on vertices within 4 mm of the brow's polyline, at
    least the radius plus :data:`LANDMARK_CLEARANCE` from every point of
    ``protect``, the radius plus three mean edge lengths from the border, and
    clear of each other by three mean edge lengths.  A hole that does not fit
    is left out (a brow may get fewer).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    brows : sequence of (k, 3) array_like of float
        Points along each brow, in order (a brow's annotation loop or centre line).
    rng : numpy.random.Generator
    per_brow : int
        Largest number of holes per brow.
    radius : (float, float)
        Smallest and largest radius (mm).
    protect : (k, 3) array_like of float, optional
        Points (landmarks) the holes keep away from.

    Returns
    -------
    F : (m', 3) int64
        The remaining triangles (vertices are not renumbered).
    """
    if isinstance(per_brow, bool) or not isinstance(per_brow, (int, np.integer)) or per_brow < 0:
        raise ValueError(f"per_brow must be an integer >= 0, got {per_brow!r}")
    low, high = (float(r) for r in radius)
    if not 0 < low <= high:
        raise ValueError(f"radius must be (smallest, largest) with 0 < smallest <= largest, got {radius!r}")
    edge = mean_edge_length(V, F)
    used = np.unique(F)
    border = np.unique(boundary_edges(F))
    to_border = cKDTree(V[border]).query(V[used])[0] if len(border) else np.full(len(used), np.inf)
    if protect is not None and len(protect):
        to_marks = cKDTree(np.asarray(protect, dtype=np.float64).reshape(-1, 3)).query(V[used])[0]
    else:
        to_marks = np.full(len(used), np.inf)
    centres, radii = [], []
    for line in brows:
        along = _distance_to_polyline(V[used], np.asarray(line, dtype=np.float64).reshape(-1, 3)) <= 4.0
        for _ in range(per_brow):
            r = rng.uniform(low, high)
            ok = along & (to_marks > r + LANDMARK_CLEARANCE) & (to_border > r + 3 * edge)
            for c, rc in zip(centres, radii):
                ok &= np.linalg.norm(V[used] - V[c], axis=1) > r + rc + 3 * edge
            candidates = used[ok]
            if len(candidates):
                centres.append(candidates[rng.integers(len(candidates))])
                radii.append(r)
    if not centres:
        return np.ascontiguousarray(F)
    inside = (np.linalg.norm(V[:, None, :] - V[centres][None, :, :], axis=2) <= np.array(radii)).any(axis=1)
    return _remove_bow_ties(V, np.ascontiguousarray(F[~inside[F].any(axis=1)]))


def range_resample(V, F, count: int, rng: np.random.Generator, *, max_edge_ratio: float = 5.0):
    """Sample the surface again as a range image seen from the viewer (+z), of about ``count`` vertices.

    A stereo scanner returns depth on its own regular grid, coarser than a
    model's mesh.  The grid is regular in (x, y), with a random offset, and
    a spacing chosen (by a few trials) so that the result has about
    ``count`` vertices; each grid point takes the z of the surface under it
    (barycentric interpolation in the triangle it falls in; where the
    surface folds over, the layer nearest the viewer, the largest z), grid
    points with no surface under them are dropped, and the rest are
    triangulated by :func:`tprl.io.rangegrid.grid_mesh`, which drops
    triangles across depth jumps and orients the normals to +z.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    count : int
        About how many vertices the result should have (at least 200).
    rng : numpy.random.Generator
        Draws the grid's offset.
    max_edge_ratio : float
        Passed to :func:`~tprl.io.rangegrid.grid_mesh`.

    Returns
    -------
    V : (n', 3) float64
        Grid points on the surface (``n'`` within a few percent of ``count``
        unless the surface is too small to tell).
    F : (m', 3) int64

    Examples
    --------
    >>> y, x = np.mgrid[0:21, 0:21] * 5.0
    >>> P = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    >>> i = np.arange(20)[:, None] * 21 + np.arange(20)[None, :]
    >>> F = np.concatenate([np.stack([i, i + 1, i + 22], -1), np.stack([i, i + 22, i + 21], -1)]).reshape(-1, 3)
    >>> W, G = range_resample(P, F, 1000, np.random.default_rng(0))
    >>> bool(900 < len(W) < 1100 and np.abs(W[:, 2]).max() == 0)
    True
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < MIN_RESAMPLE:
        raise ValueError(f"count must be an integer >= {MIN_RESAMPLE}, got {count!r}")
    T = V[F]
    spacing = _grid_spacing(V, F, count)
    phase = rng.random(2)
    best = None
    for _ in range(6):
        P, valid = _range_image(T, spacing, phase)
        grid = grid_mesh(P, valid, max_edge_ratio=max_edge_ratio, name="range image")
        n = grid.n_vertices
        if best is None or abs(n - count) < abs(best.n_vertices - count):
            best = grid
        if abs(n - count) <= 0.03 * count:
            break
        spacing *= math.sqrt(n / count)
    return np.array(best.V), np.array(best.F)


def add_spikes(V, F, count: int, rng: np.random.Generator, *, protect=None, height=(5.0, 25.0)):
    """Move ``count`` vertices far off the surface along their normal, as range sensors leave spikes.

    Each spike is an interior vertex moved by a random height, up or down
    along its normal, uniform in ``height`` but at least four mean edge
    lengths; it is kept only if it lands at least that far from the surface,
    and no two spikes share an edge.  So every edge of a spike is longer
    than four mean edges: a cleaning step finds them by their long edges.
    Spikes keep :data:`LANDMARK_CLEARANCE` from every point of ``protect``.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    count : int
        Number of spikes.
    rng : numpy.random.Generator
    protect : (k, 3) array_like of float, optional
        Points (landmarks) the spikes keep away from.
    height : (float, float)
        Smallest and largest height (mm).

    Returns
    -------
    V : (n, 3) float64
        New vertex positions (the triangles are unchanged).

    Raises
    ------
    TprlError
        If fewer than ``count`` spikes fit.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"count must be an integer >= 0, got {count!r}")
    if not 0 < float(height[0]) <= float(height[1]):
        raise ValueError(f"height must be (smallest, largest) with 0 < smallest <= largest, got {height!r}")
    V = np.asarray(V, dtype=np.float64)
    edge = mean_edge_length(V, F)
    low = max(float(height[0]), 4 * edge)
    high = max(float(height[1]), low)
    used = np.unique(F)
    candidates = np.setdiff1d(used, boundary_edges(F).ravel())
    if protect is not None and len(protect):
        far = cKDTree(np.asarray(protect, dtype=np.float64).reshape(-1, 3)).query(V[candidates])[0]
        candidates = candidates[far > LANDMARK_CLEARANCE]
    candidates = candidates[rng.permutation(len(candidates))]
    normals = np.nan_to_num(igl.per_vertex_normals(V, F))
    lift = rng.uniform(low, high, len(candidates)) * rng.choice([-1.0, 1.0], len(candidates))
    tips = V[candidates] + normals[candidates] * lift[:, None]
    E = mesh_edges(F)
    adjacency = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V), len(V))).tocsr()
    adjacency = (adjacency + adjacency.T).tocsr()
    blocked = np.zeros(len(V), dtype=bool)
    chosen = []
    chunk = 16 * max(count, 1)  # the distance to the surface only for as many candidates as needed
    for start in range(0, len(candidates), chunk):
        if len(chosen) == count:
            break
        part = np.ascontiguousarray(tips[start:start + chunk])
        clear = np.sqrt(igl.point_mesh_squared_distance(part, V, F)[0]) >= low
        for k in start + np.flatnonzero(clear):
            v = candidates[k]
            if blocked[v]:
                continue
            chosen.append(k)
            blocked[v] = True
            blocked[adjacency.indices[adjacency.indptr[v]:adjacency.indptr[v + 1]]] = True
            if len(chosen) == count:
                break
    if len(chosen) < count:
        raise TprlError(f"only {len(chosen)} spikes fit on the surface, {count} were asked for")
    out = V.copy()
    out[candidates[chosen]] = tips[chosen]
    return out


def depth_noise(V, sigma: float, rng: np.random.Generator):
    """Move each vertex along the viewing direction z by an independent ``N(0, sigma^2)`` amount.

    A stereo or structured-light scanner measures depth, so its noise is
    along its line of sight, not along the surface normal.

    Parameters
    ----------
    V : (n, 3) float64
        Vertices of a frontal face (the viewer looks along -z from +z).
    sigma : float
        Standard deviation (mm).
    rng : numpy.random.Generator

    Returns
    -------
    V : (n, 3) float64
        New vertex positions; only z changes, by an RMS amount ``sigma``.

    Examples
    --------
    >>> V = np.zeros((4, 3))
    >>> W = depth_noise(V, 0.5, np.random.default_rng(0))
    >>> bool((W[:, :2] == 0).all() and (W[:, 2] != 0).all())
    True
    """
    V = np.array(V, dtype=np.float64)
    V[:, 2] += sigma * rng.standard_normal(len(V))
    return V


def _outer_border(F):
    """The vertices (sorted) of the longest boundary loop: the outer border, not a hole or the mouth."""
    loops = igl.boundary_loop_all(np.ascontiguousarray(F, dtype=np.int64)) if len(F) else []
    if not loops:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.asarray(max(loops, key=len), dtype=np.int64))


def _largest_piece(V, F):
    """The faces of the connected component with the most faces."""
    if len(F) == 0:
        return F
    _, labels = connected_components(F, len(V))
    face_labels = labels[F[:, 0]]
    values, counts = np.unique(face_labels, return_counts=True)
    return np.ascontiguousarray(F[face_labels == values[counts.argmax()]])


def _remove_bow_ties(V, F, rounds: int = 10):
    """Cut away the triangles round vertices where two pieces of border meet (more than 2 border edges)."""
    for _ in range(rounds):
        E = boundary_edges(F)
        count = np.bincount(E.ravel(), minlength=len(V))
        bad = count > 2
        if not bad.any():
            break
        F = _largest_piece(V, F[~bad[F].any(axis=1)])
    return np.ascontiguousarray(F)


def _compact_tracked(V, F, index, names, mesh_name: str, *, annotation_may_go: bool = False):
    """:func:`~tprl.mesh.compact`, and the tracked vertices ``index`` renumbered (-1: lost, for annotation points only).

    The first ``len(names)`` entries of ``index`` are the landmarks ``names``;
    losing one, or an annotation point unless ``annotation_may_go``, is an error.
    """
    V, F, new_index = compact(V, F)
    index = new_index[index]
    lost = np.flatnonzero(index < 0)
    if len(lost) and (lost[0] < len(names) or not annotation_may_go):  # pragma: no cover - the steps keep clear
        what = f"landmark {names[lost[0]]!r}" if lost[0] < len(names) else f"annotation point {lost[0] - len(names)}"
        raise TprlError(f"{mesh_name}: an artifact removed the surface under {what}")
    return V, F, index


def _grid_spacing(V, F, count: int) -> float:
    """First guess of the range-image spacing for ``count`` points: sqrt(area seen along z / count)."""
    e1, e2 = V[F[:, 1], :2] - V[F[:, 0], :2], V[F[:, 2], :2] - V[F[:, 0], :2]
    projected = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    return math.sqrt(projected / count)


def _range_image(T, spacing: float, phase):
    """The z-buffer of triangles ``T`` (m, 3, 3) on a grid in (x, y): points (rows, cols, 3) and validity."""
    xy = T[:, :, :2].reshape(-1, 2)
    origin = xy.min(axis=0) - phase * spacing
    cols, rows = (np.floor((xy.max(axis=0) - origin) / spacing).astype(np.int64) + 1).tolist()
    lo = np.ceil((T[:, :, :2].min(axis=1) - origin) / spacing).astype(np.int64)
    hi = np.floor((T[:, :, :2].max(axis=1) - origin) / spacing).astype(np.int64)
    size = np.maximum(hi - lo + 1, 0)
    per_triangle = size[:, 0] * size[:, 1]
    tri = np.repeat(np.arange(len(T)), per_triangle)
    k = np.arange(len(tri)) - np.repeat(np.cumsum(per_triangle) - per_triangle, per_triangle)
    col = lo[tri, 0] + k % np.maximum(size[tri, 0], 1)
    row = lo[tri, 1] + k // np.maximum(size[tri, 0], 1)
    p = origin + spacing * np.stack([col, row], axis=1)
    a, b, c = T[tri, 0], T[tri, 1], T[tri, 2]
    e1, e2, q = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2], p - a[:, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-12 * spacing * spacing
    det = np.where(ok, det, 1.0)
    w1 = (q[:, 0] * e2[:, 1] - q[:, 1] * e2[:, 0]) / det
    w2 = (e1[:, 0] * q[:, 1] - e1[:, 1] * q[:, 0]) / det
    w0 = 1.0 - w1 - w2
    hit = ok & (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
    z = w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2]
    depth = np.full(rows * cols, -np.inf)
    np.maximum.at(depth, (row * cols + col)[hit], z[hit])
    gy, gx = np.mgrid[0:rows, 0:cols]
    valid = np.isfinite(depth).reshape(rows, cols)
    P = np.stack([origin[0] + spacing * gx, origin[1] + spacing * gy,
                  np.where(valid, depth.reshape(rows, cols), np.nan)], axis=-1)
    return P, valid


def _eye_outlines(mesh: FaceMesh, annotation):
    """The right then left eye's outline: its BU-3DFE annotation loop (8, 3), else its corners (2, 3)."""
    if annotation is not None and len(annotation) == _BU3DFE_ROWS:
        return [annotation[a:b] for a, b in _EYE_ROWS]
    missing = [n for pair in _EYE_CORNER_NAMES for n in pair if n not in mesh.landmarks]
    if missing:
        raise MissingLandmarkError(
            f"{mesh.name}: eye and brow holes need the eye corners, from an (83, 3) BU-3DFE annotation "
            f"or the landmarks; missing landmark(s) {', '.join(repr(n) for n in missing)}"
        )
    return [np.array([mesh.landmarks[i], mesh.landmarks[o]]) for i, o in _EYE_CORNER_NAMES]


def _brow_lines(V, F, eyes, annotation):
    """Points along each brow: its BU-3DFE annotation loop, else a line guessed above the eye's corners.

    The guess (for a frontal face, y up) runs from a quarter of the corner
    distance ``d`` inside the inner corner to a quarter beyond the outer one,
    ``0.7 d`` above the corners, each point moved to the nearest vertex.
    """
    if annotation is not None and len(annotation) == _BU3DFE_ROWS:
        return [annotation[a:b] for a, b in _BROW_ROWS]
    used = np.unique(F)
    tree = cKDTree(V[used])
    lines = []
    for outline in eyes:
        inner, outer = outline[0], outline[len(outline) // 2]
        along = outer - inner
        d = float(np.linalg.norm(along))
        up = np.array([0.0, 1.0, 0.0]) - (along[1] / d**2) * along
        up /= max(np.linalg.norm(up), 1e-12)
        guess = inner + np.linspace(-0.25, 1.25, 7)[:, None] * along + 0.7 * d * up
        lines.append(V[used[tree.query(guess)[1]]])
    return lines


def _distance_to_polyline(P, Q):
    """Distance from each point of ``P`` (n, 3) to the polyline through ``Q`` (k, 3) in order."""
    if len(Q) == 1:
        return np.linalg.norm(P - Q[0], axis=1)
    a, b = Q[:-1], Q[1:]
    ab = b - a
    t = np.einsum("nkj,kj->nk", P[:, None, :] - a[None], ab) / np.maximum((ab**2).sum(axis=1), 1e-24)
    foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(P[:, None, :] - foot, axis=2).min(axis=1)


def _carried(V, F, carrier, bary):
    """Points given by triangles ``carrier`` (k,) and barycentric coordinates ``bary`` (k, 3)."""
    return np.einsum("kj,kjd->kd", bary, V[F[carrier]])
