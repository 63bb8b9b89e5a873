"""What every mesh writer does first: check that it was given a valid mesh."""

from __future__ import annotations

from ..mesh import FaceMesh


def writable_mesh(path, mesh, F=None) -> FaceMesh:
    """Return ``mesh`` as a validated FaceMesh.

    Parameters
    ----------
    path : str or path-like
        The file to be written (the mesh's name in messages when built here).
    mesh : FaceMesh or (n, 3) array_like of float
        A mesh, or its vertices when ``F`` is given.
    F : (m, 3) array_like of int, optional
        Triangles, only with vertices as ``mesh``.

    Raises
    ------
    TypeError
        On a FaceMesh together with ``F``, or vertices without ``F``.
    ValueError
        If ``(V, F)`` is not a valid triangle mesh.
    """
    if isinstance(mesh, FaceMesh):
        if F is not None:
            raise TypeError("pass either a FaceMesh or V and F, not a FaceMesh and F")
        return mesh
    if F is None:
        raise TypeError(f"expected a FaceMesh, or V and F; got {type(mesh).__name__} without F")
    return FaceMesh(mesh, F, name=str(path))
