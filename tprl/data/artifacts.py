"""Scanner artifacts for generated faces: noise, holes, a detached fragment, a ragged border, a pose.

A real 3D scan is never the clean, cropped, frontal surface a face model
gives: the range sensor adds noise along the surface normal, specular or dark
spots (eyes, eyebrows, nostrils) leave holes, hair or a hand shows up as a
separate piece, the border of the scan is jagged, and the head is turned.
:class:`Artifacts` says which of these to add; :func:`apply_artifacts` adds
them to a :class:`~tprl.mesh.FaceMesh`, seeded by the generator it is given,
so that a population with artifacts is as reproducible as one without.

The steps, in the order :func:`apply_artifacts` runs them (each only if asked):

1. :func:`ragged_border` -- remove the triangles of a random, jagged band along
   the outer border;
2. :func:`punch_holes` -- remove the triangles within a small radius of a few
   random interior points;
3. :func:`detached_fragment` -- add a small curved patch beside the face, not
   connected to it;
4. :func:`surface_noise` -- move every vertex along its normal by a Gaussian
   amount;
5. :func:`random_pose` -- rotate the whole scan about the origin and translate it.

Landmarks (and an annotation array, for sources that have one) are carried
along: a landmark that sits on a vertex stays on that vertex, and no step
removes the surface around a landmark.  Every function here takes and returns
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

from ..errors import TprlError
from ..mesh import FaceMesh, boundary_edges, connected_components, mean_edge_length, mesh_edges

__all__ = [
    "Artifacts",
    "apply_artifacts",
    "surface_noise",
    "punch_holes",
    "ragged_border",
    "detached_fragment",
    "random_pose",
]

#: Smallest distance (mm) kept between a hole, the ragged band or the fragment and a landmark.
LANDMARK_CLEARANCE = 3.0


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

    Examples
    --------
    >>> Artifacts(noise=0.2, holes=3).enabled
    True
    >>> Artifacts.from_mapping({"noise": 0.2, "rotation": 10})
    Artifacts(noise=0.2, holes=0, hole_radius=3.0, fragment=False, ragged=0.0, rotation=10.0, translation=0.0)
    """

    noise: float = 0.0
    holes: int = 0
    hole_radius: float = 3.0
    fragment: bool = False
    ragged: float = 0.0
    rotation: float = 0.0
    translation: float = 0.0

    def __post_init__(self):
        for name in ("noise", "hole_radius", "ragged", "rotation", "translation"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"Artifacts.{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"Artifacts.{name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.hole_radius == 0:
            raise ValueError("Artifacts.hole_radius must be > 0, got 0")
        if self.rotation > 180:
            raise ValueError(f"Artifacts.rotation is in degrees and must be at most 180, got {self.rotation!r}")
        if isinstance(self.holes, bool) or not isinstance(self.holes, (int, np.integer)):
            raise TypeError(f"Artifacts.holes must be an integer count, got {self.holes!r}")
        if self.holes < 0:
            raise ValueError(f"Artifacts.holes must be >= 0, got {self.holes}")
        object.__setattr__(self, "holes", int(self.holes))
        if not isinstance(self.fragment, (bool, np.bool_)):
            raise TypeError(f"Artifacts.fragment must be True or False, got {self.fragment!r}")
        object.__setattr__(self, "fragment", bool(self.fragment))

    @property
    def enabled(self) -> bool:
        """Whether any artifact is switched on."""
        return bool(self.noise or self.holes or self.fragment or self.ragged or self.rotation or self.translation)

    @classmethod
    def from_mapping(cls, values: Mapping[str, object]) -> "Artifacts":
        """Build from a mapping (a TOML table, CLI options); unknown keys are an error."""
        if not isinstance(values, Mapping):
            raise TypeError(f"artifacts must be a mapping of option to value, got {type(values).__name__}")
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"unknown artifact option {unknown[0]!r}; known options: {', '.join(known)}")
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
        raise TypeError(f"artifacts must be None, an Artifacts or a mapping, got {type(value).__name__}")


def apply_artifacts(mesh: FaceMesh, artifacts: Artifacts, rng: np.random.Generator, *, annotation=None):
    """Add the artifacts ``artifacts`` asks for to a face mesh.

    Parameters
    ----------
    mesh : FaceMesh
        The clean face; its landmarks are carried along.
    artifacts : Artifacts
        What to add.
    rng : numpy.random.Generator
        The only source of randomness: the same generator state gives the same result.
    annotation : (k, 3) array_like of float, optional
        More points to carry along like the landmarks (a database's own landmark array).

    Returns
    -------
    mesh : FaceMesh
        A new mesh, with the same name and landmarks moved with the surface.
    annotation : (k, 3) float64 or None
        The annotation moved the same way, or None if none was given.

    Notes
    -----
    A landmark is tracked through its nearest vertex (and its offset from
    it), so a landmark on a vertex stays exactly on that vertex.  Holes, the
    ragged band and the fragment keep :data:`LANDMARK_CLEARANCE` mm away from
    every landmark and annotation point.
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

    if artifacts.ragged:
        F = ragged_border(V, F, artifacts.ragged, rng, protect=tracked)
    if artifacts.holes:
        F = punch_holes(V, F, artifacts.holes, artifacts.hole_radius, rng, protect=tracked)
    if artifacts.ragged or artifacts.holes:
        V, F, new_index = _compact(V, F)
        index = new_index[index]
        if (index < 0).any():  # pragma: no cover - the steps keep clear of the landmarks
            raise TprlError(f"{mesh.name}: an artifact removed the surface under a landmark")
    if artifacts.fragment:
        V, F = detached_fragment(V, F, rng)
    if artifacts.noise:
        V = surface_noise(V, F, artifacts.noise, rng)
    moved = V[index] + offset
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
    border = np.unique(boundary_edges(F))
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
    border = np.unique(boundary_edges(F))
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


def _compact(V, F):
    """Drop unused vertices: new ``V``, ``F`` and the map old index -> new index (-1 if dropped)."""
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    new_index = np.where(used, np.cumsum(used) - 1, -1)
    return np.ascontiguousarray(V[used]), np.ascontiguousarray(new_index[F]), new_index
