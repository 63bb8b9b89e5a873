"""The face's own directions (right, up, frontal), which eye is which, and the nose tip.

Databases disagree on what "left" means (the subject's left, or the left of
the image), and a scan may be in any pose.  The readers therefore never take
a side from a label or from the coordinate axes: they build the face's frame
from landmarks and decide by the sign of a projection.

The rule
--------
Given

- ``lateral``: a vector along the line of the eyes, of either sign (e.g. one
  outer eye corner minus the other),
- ``up``: a vector from the mouth towards the eyes,
- ``forward``: a vector whose sign says where the front of the face is (e.g.
  the nose minus a point on the eyes-mouth plane; only its sign relative to
  that plane is used),

the frontal direction is ``frontal = ± (lateral x up) / |lateral x up|``,
the normal of the plane of the eyes and the mouth, with the sign that makes
``forward . frontal > 0``; ``up`` is made orthogonal to it, and the
**subject's right** is ``right = frontal x up``.  (Check: a subject looking
along ``+z`` with ``+y`` up has ``right = z x y = -x``: their right hand is
on the viewer's left.)  A point ``p`` is on the subject's right of ``q``
when ``(p - q) . right > 0``, i.e. when the triple product
``(p - q) . (frontal x up)`` is positive.  Every quantity is built from the
landmarks alone, so the decision is unchanged by any rotation and
translation of the scan, and by the order in which a file lists the points;
a mirrored scan (a reflection) swaps the sides, as it should.

The nose tip
------------
:func:`most_prominent_vertex` takes the vertex that lies farthest along
``frontal`` among the vertices within ``radius`` of a centre near the nose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LandmarkError

__all__ = ["FaceFrame", "face_frame", "is_subject_right", "most_prominent_vertex"]

# Vectors shorter than this (relative to the input's scale) count as degenerate.
_DEGENERATE = 1e-9


@dataclass(frozen=True)
class FaceFrame:
    """The face's orthonormal directions.

    Attributes
    ----------
    right : (3,) float64
        Towards the subject's right hand: ``frontal x up``.
    up : (3,) float64
        From the mouth towards the eyes, orthogonal to ``frontal``.
    frontal : (3,) float64
        Out of the face, the way the nose points.
    """

    right: np.ndarray
    up: np.ndarray
    frontal: np.ndarray

    def matrix(self) -> np.ndarray:
        """The rows ``(-right, up, frontal)`` as a (3, 3) rotation: in its coordinates
        the subject looks along ``+z`` with ``+y`` up and their left hand at ``+x``."""
        return np.stack([-self.right, self.up, self.frontal])


def face_frame(lateral, up, forward, *, name: str = "face") -> FaceFrame:
    """Build the face's frame from three rough directions (see the module docstring).

    Parameters
    ----------
    lateral : (3,) array_like of float
        Along the eye line, either sign.
    up : (3,) array_like of float
        From the mouth towards the eyes.
    forward : (3,) array_like of float
        Any vector pointing to the front side of the plane of ``lateral`` and ``up``.
    name : str
        The scan, for error messages.

    Returns
    -------
    frame : FaceFrame

    Raises
    ------
    LandmarkError
        If ``lateral`` and ``up`` are (nearly) parallel or zero, or ``forward``
        lies (nearly) in their plane, so that no side can be told.
    """
    lateral, up, forward = (np.asarray(v, dtype=np.float64).reshape(3) for v in (lateral, up, forward))
    scale = max(np.linalg.norm(lateral), np.linalg.norm(up), 1e-300)
    normal = np.cross(lateral, up)
    size = np.linalg.norm(normal)
    if not np.isfinite(size) or size <= _DEGENERATE * scale**2:
        raise LandmarkError(
            f"{name}: the eye line and the eyes-mouth direction are parallel or zero; "
            "the face's frontal direction cannot be found"
        )
    frontal = normal / size
    side = float(forward @ frontal)
    if abs(side) <= _DEGENERATE * max(np.linalg.norm(forward), scale):
        raise LandmarkError(
            f"{name}: the nose lies in the plane of the eyes and the mouth; "
            "the front of the face cannot be told from the back"
        )
    if side < 0:
        frontal = -frontal
    up = up - (up @ frontal) * frontal
    up /= np.linalg.norm(up)
    right = np.cross(frontal, up)
    return FaceFrame(right=right, up=up, frontal=frontal)


def is_subject_right(p, q, frame: FaceFrame) -> bool:
    """Whether point ``p`` lies on the subject's right of point ``q``.

    Parameters
    ----------
    p, q : (3,) array_like of float
    frame : FaceFrame

    Returns
    -------
    bool
        ``(p - q) . frame.right > 0``.
    """
    d = np.asarray(p, dtype=np.float64) - np.asarray(q, dtype=np.float64)
    return bool(d @ frame.right > 0)


def most_prominent_vertex(V, direction, *, centre, radius: float, name: str = "mesh") -> int:
    """The vertex farthest along ``direction`` within ``radius`` of ``centre``.

    Parameters
    ----------
    V : (n, 3) float64
        Mesh vertices.
    direction : (3,) array_like of float
        The face's frontal direction (need not be unit length).
    centre : (3,) array_like of float
        Centre of the search ball, e.g. the centroid of the nose landmarks.
    radius : float
        Radius of the search ball, > 0.
    name : str
        The mesh, for error messages.

    Returns
    -------
    index : int
        Row of ``V``; the lowest such row on a tie.

    Raises
    ------
    ValueError
        If ``radius`` is not positive.
    LandmarkError
        If no vertex lies within ``radius`` of ``centre``.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 2], [0, 1, 1], [9, 9, 9]])
    >>> most_prominent_vertex(V, [0, 0, 1], centre=[0, 0, 0], radius=3.0)
    1
    """
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    V = np.asarray(V, dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64).reshape(3)
    inside = np.flatnonzero(((V - centre) ** 2).sum(axis=1) <= radius**2)
    if inside.size == 0:
        raise LandmarkError(
            f"{name}: no vertex lies within {radius:.3g} of {np.round(centre, 3).tolist()}; "
            "are the landmarks in the mesh's coordinates?"
        )
    height = V[inside] @ np.asarray(direction, dtype=np.float64).reshape(3)
    return int(inside[int(np.argmax(height))])
