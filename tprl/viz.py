"""Figures: faces with their potentials, level curves, radial curves and 3PRL points; the study's figures.

Every ``plot_*`` function returns a :class:`matplotlib.figure.Figure` made
without :mod:`matplotlib.pyplot` (so no GUI, no global figure list, nothing to
close, and nothing shown twice in a notebook); :func:`save_figure` writes it as
PNG, SVG or PDF, chosen by the file extension, atomically.  In a notebook, run
``%matplotlib inline`` once and a returned figure is shown like any value.

A face is drawn in orthographic projection from a frame: by default its radial
frame (``stages.frame``), so that every face is shown the same way whatever its
pose, with the eye line horizontal and the subject's right on the left of the
picture.  ``view="front"`` (the default) turns the frame about the eye line to
look at the face from straight in front; ``view="axis"`` looks along the
frame's own axis (the normal of the reference-point triangle, which leans
upwards), where the radial curves appear as straight rays from C_e.  The surface is shaded by a light from
the upper left, and a scalar field (a geodesic potential, ``U3``) colours it.

The paper's figures:

- Fig. 1 (the reference points and the potentials): :func:`plot_potentials`,
  :func:`plot_level_curves`, :func:`plot_reference_points`;
- Fig. 2 (level curves, radial curves and the 3PRL points): :func:`plot_description`;
- Fig. 3 (the distance matrix): :func:`plot_distance_matrix`;
- Fig. 4 (the retrieval table with face thumbnails): :func:`plot_retrieval_table`.

The benchmark report's figures: :func:`plot_cmc` (identification), :func:`plot_roc` and
:func:`plot_det` (verification) and :func:`plot_rank1_breakdown` (rank-1 by expression or
intensity, with 95% intervals).

:func:`interactive_view` draws the same content as a rotatable 3D plotly figure
for notebooks; it needs the optional extra ``pip install 'tprl[viz]'``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .evaluation import VERIFICATION_FARS
from .mesh import REFERENCE_LANDMARKS, FaceMesh

__all__ = [
    "FIGURE_FORMATS",
    "VIEWS",
    "plot_mesh",
    "plot_potential",
    "plot_potentials",
    "plot_reference_points",
    "plot_level_curves",
    "plot_radial_curves",
    "plot_description",
    "plot_distance_matrix",
    "plot_retrieval_table",
    "plot_cmc",
    "plot_roc",
    "plot_det",
    "plot_rank1_breakdown",
    "plot_curve_weights",
    "plot_ablation_grid",
    "plot_robustness",
    "ROC_MARKED_FARS",
    "save_figure",
    "interactive_view",
]

#: File extensions :func:`save_figure` writes (lower case, without the dot).
FIGURE_FORMATS = ("png", "svg", "pdf")
#: How a face can be looked at (see :func:`plot_potential`).
VIEWS = ("front", "axis")

#: Short labels of the landmarks, for the figures.
_LANDMARK_LABELS = {
    "right_eye_outer": "right eye",
    "left_eye_outer": "left eye",
    "nose_tip": "nose tip",
    "right_eye_inner": "right inner eye",
    "left_eye_inner": "left inner eye",
}
#: Direction towards the light in the view's (up, side, axis) coordinates: upper left, in front.
_LIGHT = np.array([0.45, 0.35, 1.0]) / np.linalg.norm([0.45, 0.35, 1.0])
_FACE_GRAY = 0.86
_DPI = 100
#: A distance matrix of more scans than this is labelled by subject, not by scan.
_MAX_SCAN_TICKS = 60


def _pyplot():
    """:mod:`matplotlib.pyplot` with the off-screen Agg backend (for callers that want pyplot figures)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


# --- views, surfaces, curves -------------------------------------------------------


@dataclass(frozen=True)
class _View:
    """An orthographic frontal view: look along ``-axis`` from in front, ``up`` upwards."""

    center: np.ndarray
    up: np.ndarray
    side: np.ndarray
    axis: np.ndarray

    def project(self, P) -> np.ndarray:
        """(..., 2) picture coordinates (mm): horizontal (the subject's right on the left), vertical."""
        X = np.asarray(P, dtype=np.float64) - self.center
        return np.stack([-(X @ self.side), X @ self.up], axis=-1)

    def depth(self, P) -> np.ndarray:
        """Distance towards the viewer along the axis."""
        return (np.asarray(P, dtype=np.float64) - self.center) @ self.axis


def _view(mesh: FaceMesh, frame, view: str = "front") -> _View:
    """The view of ``frame``; see :func:`plot_potential` for what ``frame`` and ``view`` may be."""
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    along_axis = _frame_view(mesh, frame)
    return along_axis if view == "axis" else _turned_to_front(along_axis, mesh)


def _turned_to_front(v: _View, mesh: FaceMesh) -> _View:
    """``v`` turned about its side direction to look along the face's mean normal (area-weighted).

    The side direction (the eye line for a radial frame) stays horizontal; the
    face is seen from straight in front instead of along the reference-triangle
    normal, which leans 40 to 45 degrees upwards on the built-in faces (the
    nose tip stands in front of the eye corners).
    """
    V, F = mesh.V, mesh.F
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # length = twice the area
    n = (n * np.where(n @ v.axis < 0, -1.0, 1.0)[:, None]).sum(axis=0)
    n = n - (n @ v.side) * v.side
    if not np.linalg.norm(n) > 1e-12 * max(np.abs(V).max(), 1.0) ** 2:
        return v
    axis = n / np.linalg.norm(n)
    return _View(v.center, np.cross(v.side, axis), v.side, axis)


def _frame_view(mesh: FaceMesh, frame) -> _View:
    if frame is None:
        return _default_view(mesh)
    if hasattr(frame, "frame") and hasattr(frame, "potential"):  # DescriptionStages
        frame = frame.frame
    if all(hasattr(frame, a) for a in ("center", "up", "side", "axis")):  # RadialFrame
        return _View(*(np.asarray(getattr(frame, a), dtype=np.float64) for a in ("center", "up", "side", "axis")))
    if hasattr(frame, "center") and hasattr(frame, "frame"):  # Descriptor
        frame = (frame.center, frame.frame)
    if isinstance(frame, tuple) and len(frame) == 2:
        center = np.asarray(frame[0], dtype=np.float64)
        matrix = np.asarray(frame[1], dtype=np.float64)
        if center.shape != (3,) or matrix.shape != (3, 3) or not (np.isfinite(center).all()
                                                                  and np.isfinite(matrix).all()):
            raise ValueError(f"a frame given as (center, matrix) needs a (3,) center and a (3, 3) matrix "
                             f"(rows up, side, axis), got {center.shape} and {matrix.shape}")
        return _View(center, *matrix)
    raise TypeError("frame must be a RadialFrame, a Descriptor, DescriptionStages, a (center, (3, 3) matrix) "
                    f"pair or None, got {type(frame).__name__}")


def _default_view(mesh: FaceMesh) -> _View:
    """The frame of the reference points (centred on the nose tip) if the mesh has them, else along +z."""
    if all(n in mesh.landmarks for n in REFERENCE_LANDMARKS):
        from .errors import TprlError
        from .radial import radial_frame

        references = mesh.landmark_points(REFERENCE_LANDMARKS)
        try:
            f = radial_frame(references[2], references)
            return _View(f.center, f.up, f.side, f.axis)
        except TprlError:
            pass
    return _View(mesh.V.mean(axis=0), np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0]),
                 np.array([0.0, 0.0, 1.0]))


def _face_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _draw_surface(ax, mesh: FaceMesh, view: _View, values=None, *, cmap="viridis", vmin=None, vmax=None,
                  edges: bool = False):
    """Draw the triangles that face the viewer, far to near, lit from the upper left.

    Returns the :class:`~matplotlib.cm.ScalarMappable` of ``values`` (for a
    colorbar), or None without values.
    """
    import matplotlib as mpl
    from matplotlib.collections import PolyCollection

    V, F = mesh.V, mesh.F
    n = _face_normals(V, F)
    facing = n @ view.axis
    if np.median(facing) < 0:  # triangles oriented into the face
        n, facing = -n, -facing
    keep = np.flatnonzero(facing > 0)
    keep = keep[np.argsort(view.depth(V[F[keep]].mean(axis=1)), kind="stable")]
    # smooth shading: light each vertex by its normal (the area-weighted mean of its triangles'), and each
    # triangle by the mean of its vertices, so that the facets do not show (and PNGs stay small)
    light = np.stack([view.up, view.side, view.axis]).T @ _LIGHT
    area_normals = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area_normals *= np.sign(np.sum(area_normals * n, axis=1, keepdims=True))  # as oriented above
    vertex_normals = np.zeros_like(V)
    for c in range(3):
        np.add.at(vertex_normals, F[:, c], area_normals)
    vertex_normals /= np.maximum(np.linalg.norm(vertex_normals, axis=1, keepdims=True), 1e-300)
    lit = 0.25 + 0.75 * np.clip(vertex_normals @ light, 0.0, 1.0)[F[keep]].mean(axis=1)
    mappable = None
    if values is None:
        rgb = np.repeat((_FACE_GRAY * lit)[:, None], 3, axis=1)
    else:
        finite = values[np.isfinite(values)]
        lo = float(finite.min()) if vmin is None and finite.size else (vmin if vmin is not None else 0.0)
        hi = float(finite.max()) if vmax is None and finite.size else (vmax if vmax is not None else 1.0)
        norm = mpl.colors.Normalize(lo, hi if hi > lo else lo + 1.0)
        cmap = mpl.colormaps[cmap] if isinstance(cmap, str) else cmap
        per_face = values[F[keep]].mean(axis=1)
        rgb = cmap(norm(np.where(np.isfinite(per_face), per_face, lo)))[:, :3]
        rgb[~np.isfinite(per_face)] = _FACE_GRAY
        rgb = rgb * (0.35 + 0.65 * lit)[:, None]
        mappable = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    xy = view.project(V)[F[keep]]
    # no antialiasing between triangles (they are smaller than a pixel or two: blending their edges
    # would only add noise); each triangle's edge in its own colour closes the seams
    polys = PolyCollection(xy, facecolors=rgb, edgecolors="0.25" if edges else rgb,
                           linewidths=0.15 if edges else 0.3, antialiaseds=edges, rasterized=True, zorder=1)
    ax.add_collection(polys, autolim=False)  # the limits are set below: no need to measure 10^4 polygons
    lo, hi = xy.reshape(-1, 2).min(axis=0), xy.reshape(-1, 2).max(axis=0)
    pad = 0.02 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()
    return mappable


def _draw_polylines(ax, view: _View, polylines, *, colors="white", linewidth=0.8, zorder=3):
    """Project and draw polylines ((p, 3) arrays) as one line collection."""
    from matplotlib.collections import LineCollection

    lines = [view.project(P) for P in polylines if len(P) >= 2]
    if lines:
        ax.add_collection(LineCollection(lines, colors=colors, linewidths=linewidth, zorder=zorder))


def _draw_landmarks(ax, mesh: FaceMesh, view: _View, names, *, labels: bool = True, reference=REFERENCE_LANDMARKS):
    """Stars for the reference points, dots for other landmarks, with their names."""
    names = [n for n in names if n in mesh.landmarks]
    if not names:
        return
    P = view.project(mesh.landmark_points(names))
    for name, (x, y) in zip(names, P):
        main = name in reference
        ax.scatter([x], [y], s=110 if main else 30, marker="*" if main else "o", color="cyan" if main else "yellow",
                   edgecolors="black", linewidths=0.6, zorder=6)
        if labels:
            ax.annotate(_LANDMARK_LABELS.get(name, name), (x, y), xytext=(4, 5) if main else (3, -11),
                        textcoords="offset points",
                        fontsize=7, color="black", zorder=7,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))


def _figure(ax, figsize, dpi=_DPI):
    """``(figure, ax)``: a new figure with one axes, or the root figure of ``ax``."""
    if ax is not None:
        return _root_figure(ax), ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    return fig, fig.add_subplot()


def _root_figure(ax):
    try:
        return ax.get_figure(root=True)
    except TypeError:  # matplotlib < 3.10
        fig = ax.figure
        return getattr(fig, "figure", fig) or fig


def _check_mesh(mesh):
    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")


def _check_stages(stages):
    from .descriptor import DescriptionStages

    if not isinstance(stages, DescriptionStages):
        raise TypeError(f"stages must be DescriptionStages (from tprl.describe_stages), got {type(stages).__name__}")


def _check_values(mesh: FaceMesh, values, name="values") -> np.ndarray:
    values = np.asarray(values)
    if values.shape != (mesh.n_vertices,) or not np.issubdtype(values.dtype, np.number):
        raise ValueError(f"{name} must be a ({mesh.n_vertices},) array of numbers, one per vertex of "
                         f"{mesh.name}, got {values.dtype} {values.shape}")
    return values.astype(np.float64)


def _iso_lines(mesh: FaceMesh, values, levels):
    """Level curves of ``values`` at ``levels`` (an int: that many values evenly inside the range)."""
    from .levels import level_curves

    finite = values[np.isfinite(values)]
    if isinstance(levels, (int, np.integer)) and not isinstance(levels, bool):
        if levels < 1:
            raise ValueError(f"levels must be a positive number of curves or a sequence of values, got {levels}")
        lo, hi = float(finite.min()), float(finite.max())
        levels = lo + (hi - lo) * np.arange(1, levels + 1) / (levels + 1)
    levels = np.atleast_1d(np.asarray(levels, dtype=np.float64))
    if levels.ndim != 1 or not np.isfinite(levels).all():
        raise ValueError(f"levels must be a positive int or a 1-D sequence of finite values, got {levels!r}")
    safe = np.where(np.isfinite(values), values, (finite.max() if finite.size else 0.0) + 1e9)
    return [P for pieces in level_curves(mesh.V, mesh.F, safe, levels) for P in pieces]


# --- faces --------------------------------------------------------------------------


def plot_mesh(mesh: FaceMesh, frame=None, *, ax=None, edges: bool = False, landmarks: bool = True,
              view: str = "front", title: str | None = None):
    """A shaded frontal view of a mesh, e.g. a raw scan or its pre-processed version.

    Parameters
    ----------
    mesh : FaceMesh
    frame : optional
        The view; see :func:`plot_potential`.
    ax : matplotlib Axes, optional
        Draw into this; a new figure otherwise.
    edges : bool
        Draw the triangle edges too (to see a remeshing).
    landmarks : bool
        Mark the mesh's named landmarks.
    view : {"front", "axis"}
        How to look at the face (see :func:`plot_potential`).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_mesh(mesh)
    fig, ax = _figure(ax, (4.5, 5.0))
    camera = _view(mesh, frame, view)
    _draw_surface(ax, mesh, camera, edges=edges)
    if landmarks:
        _draw_landmarks(ax, mesh, camera, list(mesh.landmarks))
    ax.set_title(title if title is not None else f"{mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} faces",
                 fontsize=9)
    return fig


def plot_potential(mesh: FaceMesh, values, frame=None, *, ax=None, levels=None, cmap="viridis", vmin=None,
                   vmax=None, colorbar: bool = True, label: str = "potential (mm)",
                   reference=REFERENCE_LANDMARKS, view: str = "front", title: str | None = None):
    """A shaded face coloured by a scalar field: a geodesic potential, ``U3``, or anything per vertex.

    Parameters
    ----------
    mesh : FaceMesh
    values : (n,) float64
        One value per vertex; non-finite values are drawn gray.
    frame : RadialFrame, Descriptor, DescriptionStages or (center, (3, 3) matrix), optional
        The view: look along the frame's axis with its up direction upwards
        (matrix rows: up, side, axis).  By default the frame of the mesh's
        reference points, centred on the nose tip, or else the view along +z
        with +y up.
    ax : matplotlib Axes, optional
        Draw into this; a new figure otherwise.
    levels : int or sequence of float, optional
        Also draw the exact level curves of ``values``: that many evenly
        spaced inside its range, or at these values.
    cmap : str or Colormap
    vmin, vmax : float, optional
        The colour range; that of the finite values by default.
    colorbar : bool
    label : str
        The colorbar's label.
    reference : sequence of str
        Landmarks to mark (those the mesh has); ``()`` for none.
    view : {"front", "axis"}
        ``"front"`` (the default): the frame turned about its side direction
        until it looks at the face from straight in front (along the mean
        surface normal); ``"axis"``: along the frame's axis itself, where the
        radial curves, plane sections through the axis, appear as straight rays.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    TypeError
        If ``mesh`` is not a FaceMesh or ``frame`` of an unknown type.
    ValueError
        If ``values`` is not one number per vertex, or ``levels`` is bad.

    Examples
    --------
    >>> from tprl.surfaces import icosphere
    >>> V, F = icosphere(1.0, subdivisions=2)
    >>> fig = plot_potential(FaceMesh(V, F, name="sphere"), V[:, 1], levels=4)
    >>> [float(s) for s in fig.get_size_inches()]
    [4.5, 5.0]
    """
    _check_mesh(mesh)
    values = _check_values(mesh, values)
    fig, ax = _figure(ax, (4.5, 5.0))
    camera = _view(mesh, frame, view)
    mappable = _draw_surface(ax, mesh, camera, values, cmap=cmap, vmin=vmin, vmax=vmax)
    if levels is not None:
        _draw_polylines(ax, camera, _iso_lines(mesh, values, levels), colors="white", linewidth=0.7)
    _draw_landmarks(ax, mesh, camera, [n for n in reference], labels=False, reference=reference)
    if colorbar:
        fig.colorbar(mappable, ax=ax, shrink=0.7, pad=0.02, label=label)
    if title:
        ax.set_title(title, fontsize=9)
    return fig


def plot_potentials(stages, *, levels: bool = True, view: str = "front", title: str | None = None):
    """The geodesic potential of each reference point and their sum, side by side (the paper's Fig. 1).

    Parameters
    ----------
    stages : tprl.descriptor.DescriptionStages
        From :func:`tprl.descriptor.describe_stages`.
    levels : bool
        Draw the level curves ``lambda_1 .. lambda_K`` on the sum.
    view : {"front", "axis"}
        How to look at the face (see :func:`plot_potential`).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        One panel per reference point (its potential ``U_r``, the point
        marked), then the summed potential (``U3`` for the three points).
    """
    _check_stages(stages)
    from matplotlib.figure import Figure

    mesh, names = stages.mesh, stages.config.reference
    panels = len(names) + 1
    fig = Figure(figsize=(3.2 * panels, 4.2), dpi=_DPI, layout="constrained")
    axes = fig.subplots(1, panels, squeeze=False)[0]
    camera = _view(mesh, stages.frame, view)
    for ax, name, U in zip(axes, names, stages.potentials):
        mappable = _draw_surface(ax, mesh, camera, U, cmap="viridis")
        _draw_landmarks(ax, mesh, camera, [name], labels=False, reference=names)
        fig.colorbar(mappable, ax=ax, orientation="horizontal", shrink=0.8, pad=0.02, label="mm")
        ax.set_title(f"$U$ from the {_LANDMARK_LABELS.get(name, name)}", fontsize=9)
    ax = axes[-1]
    mappable = _draw_surface(ax, mesh, camera, stages.potential, cmap="viridis")
    if levels:
        _draw_polylines(ax, camera, [P for pieces in stages.level_curves() for P in pieces], linewidth=0.6)
    _draw_landmarks(ax, mesh, camera, names, labels=False, reference=names)
    fig.colorbar(mappable, ax=ax, orientation="horizontal", shrink=0.8, pad=0.02, label="mm")
    total = "$U_3$" if len(names) == 3 else "sum"
    ax.set_title(f"{total} and its {len(stages.levels.values)} levels" if levels else total, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_reference_points(mesh: FaceMesh, frame=None, *, ax=None, names=None, values=None,
                          reference=REFERENCE_LANDMARKS, view: str = "front", title: str | None = None):
    """A face with its reference points (stars) and other landmarks (dots), named.

    Parameters
    ----------
    mesh : FaceMesh
    frame : optional
        The view; see :func:`plot_potential`.
    ax : matplotlib Axes, optional
    names : sequence of str, optional
        The landmarks to show; all of the mesh's by default.
    values : (n,) float64, optional
        Colour the face by this field (e.g. ``stages.potential``).
    reference : sequence of str
        The landmarks drawn as reference points.
    view : {"front", "axis"}
        How to look at the face (see :func:`plot_potential`).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_mesh(mesh)
    names = list(mesh.landmarks) if names is None else list(names)
    unknown = [n for n in names if n not in mesh.landmarks]
    if unknown:
        have = ", ".join(sorted(mesh.landmarks)) or "none"
        raise ValueError(f"{mesh.name}: no landmark {unknown[0]!r} (has: {have})")
    fig, ax = _figure(ax, (4.5, 5.0))
    camera = _view(mesh, frame, view)
    _draw_surface(ax, mesh, camera, None if values is None else _check_values(mesh, values))
    _draw_landmarks(ax, mesh, camera, names, reference=tuple(reference))
    ax.set_title(title if title is not None else f"{mesh.name}: reference points", fontsize=9)
    return fig


def plot_level_curves(stages, *, ax=None, show_potential: bool = True, colorbar: bool = True,
                      view: str = "front", title: str | None = None):
    """The summed potential and its level curves ``lambda_1 .. lambda_K``, with C_e and the reference points.

    Parameters
    ----------
    stages : tprl.descriptor.DescriptionStages
    ax : matplotlib Axes, optional
    show_potential : bool
        Colour the face by the potential (the curves are white then); a gray
        face with curves coloured by level otherwise.
    colorbar : bool
    view : {"front", "axis"}
        How to look at the face (see :func:`plot_potential`).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_stages(stages)
    import matplotlib as mpl

    mesh = stages.mesh
    fig, ax = _figure(ax, (4.8, 5.0))
    camera = _view(mesh, stages.frame, view)
    curves = stages.level_curves()
    K = len(curves)
    if show_potential:
        mappable = _draw_surface(ax, mesh, camera, stages.potential)
        _draw_polylines(ax, camera, [P for pieces in curves for P in pieces], linewidth=0.7)
    else:
        _draw_surface(ax, mesh, camera)
        cmap, norm = mpl.colormaps["plasma"], mpl.colors.Normalize(1, max(K, 2))
        colors = [cmap(norm(k + 1)) for k, pieces in enumerate(curves) for _ in pieces]
        _draw_polylines(ax, camera, [P for pieces in curves for P in pieces], colors=colors, linewidth=0.9)
        mappable = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    _draw_landmarks(ax, mesh, camera, stages.config.reference, labels=False, reference=stages.config.reference)
    c = camera.project(stages.frame.center)
    ax.scatter([c[0]], [c[1]], s=40, marker="x", color="black", linewidths=1.5, zorder=6)
    if colorbar:
        fig.colorbar(mappable, ax=ax, shrink=0.7, pad=0.02, label="potential (mm)" if show_potential else "level k")
    ax.set_title(title if title is not None else f"{'$U_3$' if len(stages.config.reference) == 3 else 'potential'}"
                 f": {K} level curves, C_e (x)", fontsize=9)
    return fig


def plot_radial_curves(stages, *, ax=None, show_potential: bool = False, show_frame: bool = True,
                       view: str = "front", title: str | None = None):
    """The radial curves around C_e, coloured by angle, with the radial frame.

    Parameters
    ----------
    stages : tprl.descriptor.DescriptionStages
    ax : matplotlib Axes, optional
    show_potential : bool
        Colour the face by the potential.
    show_frame : bool
        Draw the frame's directions of angle 0 (up) and pi/2 (side) from C_e.
    view : {"front", "axis"}
        How to look at the face (see :func:`plot_potential`).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_stages(stages)
    import matplotlib as mpl

    mesh, frame = stages.mesh, stages.frame
    fig, ax = _figure(ax, (4.5, 5.0))
    camera = _view(mesh, frame, view)
    _draw_surface(ax, mesh, camera, stages.potential if show_potential else None)
    radial = stages.radial
    cmap = mpl.colormaps["hsv"]
    colors = [cmap(a / (2 * np.pi)) for a in radial.angles]
    _draw_polylines(ax, camera, radial.points, colors=colors, linewidth=1.0)
    c = camera.project(frame.center)
    ax.scatter([c[0]], [c[1]], s=40, marker="x", color="black", linewidths=1.5, zorder=6)
    if show_frame:
        length = 0.15 * float(np.ptp(camera.project(mesh.V)[:, 1]))
        for direction, label in ((frame.up, "0"), (frame.side, "π/2")):
            tip = camera.project(frame.center + length * direction)
            ax.annotate("", tip, c, arrowprops=dict(arrowstyle="-|>", color="red", lw=1.5), zorder=7)
            ax.annotate(label, tip, xytext=(3, 3), textcoords="offset points", color="red", fontsize=8, zorder=7)
    _draw_landmarks(ax, mesh, camera, REFERENCE_LANDMARKS, labels=False)
    ax.set_title(title if title is not None else f"{len(radial.angles)} radial curves from C_e (x)", fontsize=9)
    return fig


def plot_description(stages, descriptor=None, *, ax=None, show_potential: bool = True,
                     show_levels: bool = True, show_radial: bool = True, show_points: bool = True,
                     show_reference: bool = True, view: str = "front", title: str | None = None):
    """A face with its level curves, radial curves, 3PRL points and reference points (the paper's Fig. 2).

    Parameters
    ----------
    stages : tprl.descriptor.DescriptionStages
        From :func:`tprl.descriptor.describe_stages`.
    descriptor : tprl.descriptor.Descriptor, optional
        Its points are drawn if given.
    ax : matplotlib Axes, optional
        Draw into this; a new figure otherwise.
    show_potential, show_levels, show_radial, show_points, show_reference : bool
        What to draw: the face coloured by the potential (gray otherwise), the
        level curves (white), the radial curves (orange), the descriptor's
        points (red), the reference points (cyan stars) and C_e (x).
    view : {"front", "axis"}
        How to look at the face (see :func:`plot_potential`).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_stages(stages)
    mesh, frame = stages.mesh, stages.frame
    fig, ax = _figure(ax, (5.0, 6.0), dpi=120)
    camera = _view(mesh, frame, view)
    _draw_surface(ax, mesh, camera, stages.potential if show_potential else None)
    if show_levels:
        _draw_polylines(ax, camera, [P for pieces in stages.level_curves() for P in pieces],
                        colors="white" if show_potential else "royalblue", linewidth=0.6)
    if show_radial:
        _draw_polylines(ax, camera, stages.radial.points, colors="orange", linewidth=0.6)
    if descriptor is not None and show_points:
        q = camera.project(descriptor.points_valid())
        ax.scatter(q[:, 0], q[:, 1], s=6, color="red", zorder=5, label="3PRL points")
    if show_reference:
        refs = camera.project(mesh.landmark_points(stages.config.reference))
        ax.scatter(refs[:, 0], refs[:, 1], s=60, marker="*", color="cyan", edgecolors="black", linewidths=0.6,
                   zorder=6, label="reference points")
    c = camera.project(frame.center)
    ax.scatter([c[0]], [c[1]], s=30, marker="x", color="black", zorder=6, label="C_e")
    ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    if title:
        ax.set_title(title, fontsize=9)
    return fig


def _draw_face(ax, mesh, center, frame_matrix):
    """A shaded frontal view of a mesh in a face's radial frame (rows up, side, axis), with a frame around it."""
    _draw_surface(ax, mesh, _view(mesh, (center, frame_matrix)))
    ax.set_axis_on()
    ax.set_xticks([])
    ax.set_yticks([])


# --- the study ----------------------------------------------------------------------


def plot_distance_matrix(matrix, infos, *, title: str | None = None):
    """The paper's Fig. 3: the distance matrix as a heatmap, scans grouped by subject as in Table 1.

    Parameters
    ----------
    matrix : tprl.distances.DistanceMatrix
    infos : sequence of ScanInfo
        In matrix order (subject by subject).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    D = np.asarray(matrix.values)
    n = len(D)
    if len(infos) != n:
        raise ValueError(f"infos must describe the {n} scans of the matrix, got {len(infos)}")
    fig = Figure(figsize=(7.5, 6.5), dpi=120, layout="constrained")
    ax = fig.add_subplot()
    im = ax.imshow(D, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=f"{matrix.metric} distance")
    subjects = [i.subject for i in infos]
    starts = [k for k in range(n) if k == 0 or subjects[k] != subjects[k - 1]]
    lw = 1.2 if len(starts) <= 30 else 0.3
    for s in starts[1:]:
        ax.axhline(s - 0.5, color="white", lw=lw)
        ax.axvline(s - 0.5, color="white", lw=lw)
    if n <= _MAX_SCAN_TICKS:
        ticks = [f"{i.subject} {i.expression}" for i in infos]
        positions = range(n)
        fontsize = max(3, min(8, int(240 / max(n, 1))))
    else:  # a database-scale matrix: one tick per subject, at the middle of its block
        blocks = list(zip(starts, starts[1:] + [n]))[:: max(1, math.ceil(len(starts) / _MAX_SCAN_TICKS))]
        positions = [(first + end - 1) / 2 for first, end in blocks]
        ticks = [subjects[first] for first, _ in blocks]
        fontsize = max(3, min(8, int(240 / max(len(blocks), 1))))
    ax.set_xticks(positions)
    ax.set_yticks(positions)
    ax.set_xticklabels(ticks, rotation=90, fontsize=fontsize)
    ax.set_yticklabels(ticks, fontsize=fontsize)
    ax.set_title(title or f"Distance matrix ({matrix.metric}), {n} scans", fontsize=10)
    return fig


def plot_retrieval_table(retrieval, infos, meshes, descriptors, *, title: str | None = None,
                         max_queries: int | None = None, max_rank: int | None = None):
    """The paper's Fig. 4: one row per query, the query then its retrieved faces; wrong ones framed in red.

    Parameters
    ----------
    retrieval : tprl.retrieval.RetrievalResult
    infos : sequence of ScanInfo
    meshes : sequence of FaceMesh
        The faces, in the same order.
    descriptors : sequence of Descriptor
        Their descriptors (the frames give each face's frontal view).
    title : str, optional
    max_queries, max_rank : int, optional
        Show only the first queries / the first ranks of each (a full protocol
        has 100 queries of 24); the title says what was left out.  The error
        count in the title is always the whole retrieval's.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    queries = retrieval.queries
    if not queries:
        raise ValueError("the retrieval has no query to show")
    for name, value in (("max_queries", max_queries), ("max_rank", max_rank)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
            raise ValueError(f"{name} must be a positive integer or None, got {value!r}")
    depth = max(len(q.retrieved) for q in queries)
    shown_queries = queries[:max_queries] if max_queries else queries
    rank = min(depth, max_rank) if max_rank else depth
    left_out = []
    if len(shown_queries) < len(queries):
        left_out.append(f"first {len(shown_queries)} of {len(queries)} queries")
    if rank < depth:
        left_out.append(f"ranks 1-{rank} of {depth}")
    queries = shown_queries
    width = 1 + rank
    fig = Figure(figsize=(1.5 * width, 1.7 * len(queries)), dpi=110, layout="constrained")
    axes = fig.subplots(len(queries), width, squeeze=False)
    for row, q in zip(axes, queries):
        for ax in row:
            ax.set_axis_off()
        for col, k in enumerate((q.query, *q.retrieved[:rank])):
            ax = row[col]
            _draw_face(ax, meshes[k], descriptors[k].center, descriptors[k].frame)
            wrong = k in q.wrong
            color = "red" if wrong else ("black" if col == 0 else "0.7")
            for spine in ax.spines.values():
                spine.set_edgecolor(color)
                spine.set_linewidth(3 if wrong else 1)
            ax.set_title(("query " if col == 0 else "") + f"{infos[k].subject} {infos[k].expression}",
                         fontsize=7, color="red" if wrong else "black")
    note = f" ({'; '.join(left_out)} shown)" if left_out else ""
    fig.suptitle(title or f"Retrieval: {retrieval.errors} wrong of {retrieval.retrievals}{note}", fontsize=10)
    return fig


# --- the benchmark report -----------------------------------------------------------

#: Line styles and markers cycled with the ten tab10 colours, so that up to 20 curves differ in colour or style.
_LINE_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
#: Hatches that tell apart bars past the tenth metric (whose colours repeat).
_HATCHES = ("", "//", "..", "xx")
#: The false accept rates marked on a ROC and a DET, where they lie inside the axis: those of the reports' VRs.
ROC_MARKED_FARS = VERIFICATION_FARS
_ROC_MIN_FAR = 1e-4
#: A DET's rates are drawn from 1e-4 (or the smallest positive rate, if smaller) to 99%, clipped to that range.
_DET_MIN_RATE = 1e-4
_DET_MAX_RATE = 0.99
#: The rates a DET axis may label (those inside the axis), with the decades below 1e-4 when it reaches them.
_DET_TICKS = (1e-4, 1e-3, 1e-2, 0.05, 0.2, 0.5, 0.8, 0.95, 0.99)
_REPORT_WIDTH = 6.5


def _check_labelled(values, name: str, what: str) -> None:
    if not isinstance(values, Mapping):
        raise TypeError(f"{name} must be a dict of label -> {what}, got {type(values).__name__}")
    if not values:
        raise ValueError(f"{name} is empty: give at least one label -> {what}")


def _rate_array(values, where: str, what: str) -> np.ndarray:
    """``values`` as a non-empty 1-D float64 array of finite rates in [0, 1]; ``where`` names it in errors."""
    a = np.asarray(values)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{where}: {what} must be numbers, got an array of {a.dtype}")
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{where}: {what} must be a non-empty 1-D array, got shape {a.shape}")
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"{where}: {what} must be finite, got {int((~np.isfinite(a)).sum())} non-finite value(s)")
    if a.min() < 0.0 or a.max() > 1.0:
        raise ValueError(f"{where}: {what} must lie in [0, 1], got values from {a.min():g} to {a.max():g}")
    return a


def _interval(rate: float, lo_hi, where: str) -> tuple[float, float]:
    """``(lo, hi)`` checked: two rates with lo <= rate <= hi."""
    if np.shape(lo_hi) != (2,):
        raise ValueError(f"{where}: the interval must be a pair (lo, hi), got {lo_hi!r}")
    lo, hi = _rate_array(lo_hi, where, "the interval (lo, hi)")
    if not lo <= rate <= hi:
        raise ValueError(f"{where}: the interval (lo, hi) = ({lo:g}, {hi:g}) must contain the rate {rate:g}")
    return float(lo), float(hi)


def _legend_columns(labels, width: float = _REPORT_WIDTH) -> tuple[int, int]:
    """``(columns, rows)`` of a legend of ``labels`` across a figure ``width`` inches wide (7-point text)."""
    longest = max(len(label) for label in labels)
    columns = max(1, min(len(labels), int(width * 17 // (longest + 6))))
    return columns, math.ceil(len(labels) / columns)


def _legend_below(fig, ax, columns: int) -> None:
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=columns, fontsize=7, frameon=False)


def _report_figure(labels, height: float, width: float = _REPORT_WIDTH):
    """A figure for ``labels``, tall enough for their legend below the axes: ``(fig, ax, columns)``."""
    from matplotlib.figure import Figure

    columns, rows = _legend_columns([str(label) for label in labels], width)
    fig = Figure(figsize=(width, height + 0.17 * rows), dpi=_DPI, layout="constrained")
    return fig, fig.add_subplot(), columns


def _line_style(i: int) -> dict:
    import matplotlib as mpl

    colors = mpl.colormaps["tab10"].colors
    return dict(color=colors[i % len(colors)], linestyle=_LINE_STYLES[i % len(_LINE_STYLES)],
                marker=_MARKERS[i % len(_MARKERS)])


def _rank_ticks(max_rank: int) -> list[int]:
    """Rank 1, then round ranks (every 1, 2, 5, 10, 20, ... up to about 8 ticks)."""
    step = next(s for s in (m * 10 ** e for e in range(12) for m in (1, 2, 5)) if max_rank / s <= 8)
    return sorted({1, *range(step, max_rank + 1, step)})


def _check_cmc(label, value) -> tuple[np.ndarray, tuple[float, float] | None]:
    where = f"curves[{label!r}]"
    interval = None
    if isinstance(value, Mapping):
        unknown = sorted(str(k) for k in value if k not in ("cmc", "rank1_ci"))
        if "cmc" not in value or unknown:
            raise ValueError(f"{where} must be an array of rates or a dict with the keys 'cmc' and optionally "
                             f"'rank1_ci', got the keys {', '.join(map(repr, value)) or 'none'}")
        interval = value.get("rank1_ci")
        value = value["cmc"]
    cmc = _rate_array(value, where, "the identification rates (a CMC curve, ranks 1 to R)")
    if interval is not None:
        interval = _interval(float(cmc[0]), interval, f"{where}['rank1_ci']")
    return cmc, interval


def plot_cmc(curves, *, title: str | None = None, max_rank: int | None = None):
    """Cumulative match characteristic curves: the identification rate at each rank, one line per label.

    Parameters
    ----------
    curves : dict of label -> (R,) float64, or label -> dict
        The identification rates at ranks 1 to R (in [0, 1]; the curves may
        have different lengths), e.g. ``{"synthetic / hausdorff": cmc}``.  A
        label may map to ``{"cmc": (R,) float64, "rank1_ci": (lo, hi)}``
        instead: the rank-1 interval (e.g. a 95% bootstrap interval) is then
        drawn as an error bar at rank 1, nudged sideways when several curves
        have one so that they do not hide each other.
    title : str, optional
        ``""`` for none.
    max_rank : int, optional
        Draw only ranks 1 to ``max_rank``.

    Returns
    -------
    matplotlib.figure.Figure
        The curves are the axes' ``lines``, in the order of ``curves``; the
        legend is below the axes (``fig.legends[0]``).

    Raises
    ------
    TypeError
        If ``curves`` is not a dict.
    ValueError
        If it is empty, or a curve is not a 1-D array of rates in [0, 1], or
        a rank-1 interval does not contain the rank-1 rate; the message names
        the label.

    Examples
    --------
    >>> fig = plot_cmc({"hausdorff": [0.8, 0.95, 1.0], "mean": {"cmc": [0.7, 0.9, 1.0], "rank1_ci": (0.6, 0.8)}})
    >>> [line.get_xdata().tolist() for line in fig.axes[0].lines]
    [[1, 2, 3], [1, 2, 3]]
    """
    _check_labelled(curves, "curves", "CMC curve")
    if max_rank is not None and (isinstance(max_rank, bool) or not isinstance(max_rank, (int, np.integer))
                                 or max_rank < 1):
        raise ValueError(f"max_rank must be a positive integer or None, got {max_rank!r}")
    checked = {label: _check_cmc(label, value) for label, value in curves.items()}
    return _plot_cmc(checked, title=title, max_rank=max_rank)


def _plot_cmc(checked, *, title, max_rank):
    from matplotlib.ticker import FixedLocator

    fig, ax, columns = _report_figure(checked, 4.2)
    depth = max(len(cmc) for cmc, _ in checked.values())
    depth = min(depth, max_rank) if max_rank else depth
    pad = max(0.5, 0.03 * depth)
    with_interval = [label for label, (_, interval) in checked.items() if interval is not None]
    nudges = dict(zip(with_interval, np.linspace(-0.4 * pad, 0.4 * pad, len(with_interval))
                      if len(with_interval) > 1 else [0.0]))
    for i, (label, (cmc, interval)) in enumerate(checked.items()):
        cmc = cmc[:depth]
        style = _line_style(i)
        ax.plot(np.arange(1, len(cmc) + 1), cmc, **style, markersize=3.5, linewidth=1.3,
                markevery=max(1, len(cmc) // 10), label=str(label), clip_on=False, zorder=3)
        if interval is not None:
            lo, hi = interval
            ax.errorbar([1.0 + nudges[label]], [cmc[0]], yerr=[[cmc[0] - lo], [hi - cmc[0]]], fmt="none",
                        ecolor=style["color"], elinewidth=2.0, capsize=0, label="_rank-1 interval",
                        clip_on=False, zorder=4)
    ax.set_xlim(1 - pad, depth + pad)
    ax.xaxis.set_major_locator(FixedLocator(_rank_ticks(depth)))
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("rank")
    ax.set_ylabel("identification rate")
    ax.grid(True, color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.set_title(title if title is not None else "Cumulative match characteristic (CMC)", fontsize=10)
    _legend_below(fig, ax, columns)
    return fig


def _check_roc(label, value) -> tuple[np.ndarray, np.ndarray]:
    where = f"curves[{label!r}]"
    if isinstance(value, (Mapping, str)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{where} must be a pair (far, vr) of arrays, got {type(value).__name__}")
    far = _rate_array(value[0], where, "the false accept rates (far)")
    vr = _rate_array(value[1], where, "the verification rates (vr)")
    if far.shape != vr.shape:
        raise ValueError(f"{where}: far and vr must have the same length, got {far.size} and {vr.size}")
    order = np.lexsort((vr, far))
    return far[order], vr[order]


def plot_roc(curves, *, title: str | None = None):
    """ROC curves: the verification rate against the false accept rate (log scale), one line per label.

    The FAR axis runs from 1e-4 (or from the smallest positive FAR if it is
    smaller) to 1; a FAR of 0 is drawn at the axis minimum.  Dotted vertical
    lines mark the FARs of :data:`ROC_MARKED_FARS` (0.01%, 0.1% and 1%) that
    lie inside the axis (0.01% only when the axis reaches below it).

    Parameters
    ----------
    curves : dict of label -> ((n,) float64, (n,) float64)
        ``(far, vr)``: false accept rates and verification rates in [0, 1],
        e.g. the ``fpr, tpr`` of :func:`sklearn.metrics.roc_curve`.  The points
        are drawn in order of increasing FAR.
    title : str, optional
        ``""`` for none.

    Returns
    -------
    matplotlib.figure.Figure
        The first ``len(curves)`` of the axes' ``lines`` are the curves in the
        order of ``curves``; the dotted FAR marks follow.  The legend is below
        the axes (``fig.legends[0]``).

    Raises
    ------
    TypeError
        If ``curves`` is not a dict.
    ValueError
        If it is empty, or a curve is not a pair of equally long 1-D arrays of
        rates in [0, 1]; the message names the label.

    Examples
    --------
    >>> fig = plot_roc({"hausdorff": ([0.0, 0.001, 0.1, 1.0], [0.5, 0.8, 0.95, 1.0])})
    >>> ax = fig.axes[0]
    >>> ax.get_xscale(), [float(x) for x in ax.get_xlim()]
    ('log', [0.0001, 1.0])
    >>> ax.lines[0].get_xdata().tolist()
    [0.0001, 0.001, 0.1, 1.0]
    """
    _check_labelled(curves, "curves", "(far, vr) pair")
    checked = {label: _check_roc(label, value) for label, value in curves.items()}
    return _plot_roc(checked, title=title)


def _plot_roc(checked, *, title):
    fig, ax, columns = _report_figure(checked, 4.2)
    positive = [far[far > 0].min() for far, _ in checked.values() if (far > 0).any()]
    far_min = float(min([_ROC_MIN_FAR, *positive]))
    for i, (label, (far, vr)) in enumerate(checked.items()):
        ax.plot(np.maximum(far, far_min), vr, **_line_style(i), markersize=3.5, linewidth=1.3,
                markevery=max(1, len(far) // 10), label=str(label), clip_on=False, zorder=3)
    for far in ROC_MARKED_FARS:
        if far > far_min:
            _mark_far(ax, far, far)
    ax.set_xscale("log")
    ax.set_xlim(far_min, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("false accept rate (FAR)")
    ax.set_ylabel("verification rate")
    ax.grid(True, which="major", color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.set_title(title if title is not None else "Receiver operating characteristic (ROC)", fontsize=10)
    _legend_below(fig, ax, columns)
    return fig


def _mark_far(ax, far: float, x: float) -> None:
    """A dotted vertical line at ``x``, labelled ``FAR <far>%``."""
    ax.axvline(x, color="0.45", linestyle=":", linewidth=1.0, label=f"_FAR {far:g}", zorder=2)
    ax.text(x, 0.02, f"FAR {100 * far:g}%", transform=ax.get_xaxis_transform(), rotation=90,
            ha="right", va="bottom", fontsize=7, color="0.35")


def _check_det(label, value) -> tuple[np.ndarray, np.ndarray]:
    where = f"curves[{label!r}]"
    if isinstance(value, (Mapping, str)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{where} must be a pair (fmr, fnmr) of arrays, got {type(value).__name__}")
    fmr = _rate_array(value[0], where, "the false match rates (fmr)")
    fnmr = _rate_array(value[1], where, "the false non-match rates (fnmr)")
    if fmr.shape != fnmr.shape:
        raise ValueError(f"{where}: fmr and fnmr must have the same length, got {fmr.size} and {fnmr.size}")
    order = np.lexsort((-fnmr, fmr))
    return fmr[order], fnmr[order]


def plot_det(curves, *, title: str | None = None):
    """DET curves: the false non-match rate against the false match rate, both on normal-deviate axes.

    A detection error tradeoff plot draws each rate ``r`` at its normal
    deviate ``scipy.stats.norm.ppf(r)`` (the probit), where the curves of
    normally distributed genuine and impostor distances are straight lines;
    the ticks are labelled with the rates, in %.  Each axis runs from 1e-4 (or
    from the smallest positive rate on it, if smaller) to 99%; rates outside
    that range (0 and 1 among them) are drawn at its ends.  Dotted vertical
    lines mark the FARs of :data:`ROC_MARKED_FARS` that lie inside the axis.

    Parameters
    ----------
    curves : dict of label -> ((n,) float64, (n,) float64)
        ``(fmr, fnmr)``: false match rates (the FAR) and false non-match rates
        (``1 - VR``) in [0, 1], e.g. from :func:`tprl.evaluation.det_curve`.
        The points are drawn in order of increasing FMR.
    title : str, optional
        ``""`` for none.

    Returns
    -------
    matplotlib.figure.Figure
        The first ``len(curves)`` of the axes' ``lines`` are the curves in the
        order of ``curves`` (their data are the normal deviates); the dotted
        FAR marks follow.  The legend is below the axes (``fig.legends[0]``).

    Raises
    ------
    TypeError
        If ``curves`` is not a dict.
    ValueError
        If it is empty, or a curve is not a pair of equally long 1-D arrays of
        rates in [0, 1]; the message names the label.

    Examples
    --------
    >>> fig = plot_det({"hausdorff": ([0.0, 0.001, 0.1, 1.0], [1.0, 0.2, 0.05, 0.0])})
    >>> ax = fig.axes[0]
    >>> [t.get_text() for t in ax.get_xticklabels()]
    ['0.01%', '0.1%', '1%', '5%', '20%', '50%', '80%', '95%', '99%']
    >>> from scipy.stats import norm
    >>> norm.cdf(ax.lines[0].get_xdata()).round(4).tolist()  # FMR 0 and 1 at the ends of the axis
    [0.0001, 0.001, 0.1, 0.99]
    """
    _check_labelled(curves, "curves", "(fmr, fnmr) pair")
    checked = {label: _check_det(label, value) for label, value in curves.items()}
    return _plot_det(checked, title=title)


def _det_range(rates) -> tuple[float, float]:
    """``(lo, hi)`` of a DET axis for arrays of ``rates``: from 1e-4 or the smallest positive rate, to 99%."""
    positive = [r[r > 0].min() for r in rates if (r > 0).any()]
    return float(min([_DET_MIN_RATE, *positive])), _DET_MAX_RATE


def _det_ticks(lo: float, hi: float) -> list[float]:
    """The rates of :data:`_DET_TICKS` in ``[lo, hi]``, after the decades below 1e-4 down to ``lo``."""
    decades = [10.0 ** e for e in range(math.floor(math.log10(lo) + 1e-9), -4)]
    return [t for t in (*decades, *_DET_TICKS) if lo * (1 - 1e-9) <= t <= hi * (1 + 1e-9)]


def _percent(rate: float) -> str:
    """A rate as a percentage without trailing zeros or exponent: ``1e-05`` -> ``'0.001%'``."""
    return np.format_float_positional(100 * rate, precision=10, trim="-") + "%"


def _plot_det(checked, *, title):
    from matplotlib.ticker import FixedFormatter, FixedLocator
    from scipy.stats import norm

    fig, ax, columns = _report_figure(checked, 4.2)
    (x_lo, x_hi), (y_lo, y_hi) = (_det_range([c[k] for c in checked.values()]) for k in (0, 1))
    for i, (label, (fmr, fnmr)) in enumerate(checked.items()):
        ax.plot(norm.ppf(np.clip(fmr, x_lo, x_hi)), norm.ppf(np.clip(fnmr, y_lo, y_hi)), **_line_style(i),
                markersize=3.5, linewidth=1.3, markevery=max(1, len(fmr) // 10), label=str(label), clip_on=False,
                zorder=3)
    for far in ROC_MARKED_FARS:
        if x_lo < far < x_hi:
            _mark_far(ax, far, norm.ppf(far))
    for axis, lo, hi in ((ax.xaxis, x_lo, x_hi), (ax.yaxis, y_lo, y_hi)):
        ticks = _det_ticks(lo, hi)
        axis.set_major_locator(FixedLocator(norm.ppf(ticks)))
        axis.set_major_formatter(FixedFormatter([_percent(t) for t in ticks]))
    ax.set_xlim(norm.ppf(x_lo), norm.ppf(x_hi))
    ax.set_ylim(norm.ppf(y_lo), norm.ppf(y_hi))
    ax.tick_params(axis="x", labelsize=7)
    ax.set_xlabel("false match rate (FMR = FAR)")
    ax.set_ylabel("false non-match rate (FNMR = 1 - VR)")
    ax.grid(True, which="major", color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.set_title(title if title is not None else "Detection error tradeoff (DET)", fontsize=10)
    _legend_below(fig, ax, columns)
    return fig


def _check_breakdown(label, value) -> dict:
    where = f"values[{label!r}]"
    if not isinstance(value, Mapping):
        raise ValueError(f"{where} must be a dict of category -> (rate, lo, hi), got {type(value).__name__}")
    if not value:
        raise ValueError(f"{where} is empty: give at least one category -> (rate, lo, hi)")
    checked = {}
    for category, triple in value.items():
        here = f"{where}[{category!r}]"
        if np.shape(triple) != (3,):
            raise ValueError(f"{here} must be (rate, lo, hi), three numbers, got {triple!r}")
        rate, lo, hi = _rate_array(triple, here, "(rate, lo, hi)")
        checked[category] = (float(rate), *_interval(float(rate), (lo, hi), here))
    return checked


def plot_rank1_breakdown(values, *, title: str | None = None, ylabel: str = "rank-1"):
    """Grouped bars of a rate by category (expression, intensity, ...), one bar per metric, with 95% intervals.

    Parameters
    ----------
    values : dict of metric label -> dict of category -> (rate, lo, hi)
        E.g. ``{"hausdorff": {"AN": (0.9, 0.82, 0.95), "HA": ...}}``: a rate
        in [0, 1] and its interval, with ``lo <= rate <= hi``.  The categories
        (expression codes such as ``"HA"``, intensities such as ``"4"``, or
        combined such as ``"HA/4"``) are shown in the order in which they first
        appear, the metrics in the order of ``values``; a category that a
        metric lacks leaves a gap in its group.
    title : str, optional
        ``""`` for none.
    ylabel : str
        The name of the rate.

    Returns
    -------
    matplotlib.figure.Figure
        Each metric's bars are one :class:`~matplotlib.container.BarContainer`
        of the axes (labelled by the metric, its bars in category order), with
        the error bars of the intervals; the legend is below the axes
        (``fig.legends[0]``).

    Raises
    ------
    TypeError
        If ``values`` is not a dict.
    ValueError
        If it is empty, or a metric has no category, or an entry is not three
        rates in [0, 1] with ``lo <= rate <= hi``; the message names the
        metric and the category.

    Examples
    --------
    >>> fig = plot_rank1_breakdown({"hausdorff": {"HA": (0.9, 0.8, 0.95), "SU": (0.7, 0.6, 0.8)},
    ...                             "mean": {"SU": (0.75, 0.65, 0.85)}})
    >>> [t.get_text() for t in fig.axes[0].get_xticklabels()], len(fig.axes[0].patches)
    (['HA', 'SU'], 3)
    """
    _check_labelled(values, "values", "dict of category -> (rate, lo, hi)")
    if not isinstance(ylabel, str):
        raise TypeError(f"ylabel must be a str, got {type(ylabel).__name__}")
    checked = {label: _check_breakdown(label, value) for label, value in values.items()}
    return _plot_rank1_breakdown(checked, title=title, ylabel=ylabel)


def _plot_rank1_breakdown(checked, *, title, ylabel):
    import matplotlib as mpl

    categories = list(dict.fromkeys(c for rates in checked.values() for c in rates))
    position = {c: k for k, c in enumerate(categories)}
    n = len(checked)
    width = float(np.clip(1.5 + len(categories) * max(0.6, 0.16 * n), 5.0, 16.0))
    fig, ax, columns = _report_figure(checked, 4.0, width)
    bar = 0.8 / n
    colors = mpl.colormaps["tab10"].colors
    for i, (label, rates) in enumerate(checked.items()):
        present = sorted(rates, key=position.__getitem__)
        rate, lo, hi = np.array([rates[c] for c in present]).T
        ax.bar([position[c] + (i - (n - 1) / 2) * bar for c in present], rate, width=bar,
               yerr=np.stack([rate - lo, hi - rate]), color=colors[i % len(colors)],
               hatch=_HATCHES[i // len(colors) % len(_HATCHES)], edgecolor="white", linewidth=0.5,
               label=str(label), error_kw=dict(ecolor="0.15", elinewidth=0.8, capsize=min(3.0, 24.0 / n),
                                               clip_on=False))
    labels = [str(c) for c in categories]
    ax.set_xticks(range(len(categories)))
    slanted = max(map(len, labels)) * len(labels) > 6 * width  # the labels would touch each other
    ax.set_xticklabels(labels, rotation=45 if slanted else 0, ha="right" if slanted else "center")
    ax.set_xlim(-0.5, len(categories) - 0.5)
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    ax.set_title(title if title is not None else f"{ylabel} by category, with 95% intervals", fontsize=10)
    _legend_below(fig, ax, columns)
    return fig


def plot_curve_weights(weights, *, title: str | None = None):
    """The weights of the curve matchers: per radial curve (polar, up at the top), per level, per (k, j) cell.

    Parameters
    ----------
    weights : CurveWeights
        From :func:`tprl.matching.fit_weights` (``tprl fit-weights``), or fixed ones.
    title : str, optional
        ``""`` for none; by default where the weights come from.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: a polar bar chart of the radial weights (angle 0, towards
        the eyes, at the top; the bars in curve order, a bar's height its
        weight), the level weights as bars (level 1 to K), and the cell
        weights as an image (levels x radial curves).

    Examples
    --------
    >>> from tprl.matching import upper_face_weights
    >>> fig = plot_curve_weights(upper_face_weights(4, 12))
    >>> [round(float(b.get_height()), 2) for b in fig.axes[0].patches]
    [1.71, 1.71, 1.71, 1.71, 0.0, 0.0, 0.0, 0.0, 0.0, 1.71, 1.71, 1.71]
    """
    from .matching import CurveWeights

    if not isinstance(weights, CurveWeights):
        raise TypeError(f"weights must be CurveWeights, got {type(weights).__name__}")
    plt = _pyplot()
    K, M = weights.shape
    fig = plt.figure(figsize=(13.0, 4.2))
    fig.subplots_adjust(wspace=0.45)
    ax = fig.add_subplot(1, 3, 1, projection="polar")
    angles = 2 * np.pi * np.arange(M) / M
    ax.bar(angles, weights.radial, width=2 * np.pi / M * 0.9, color="tab:blue", edgecolor="white", linewidth=0.5)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_title("radial curves (0 deg: towards the eyes)", fontsize=9)
    ax = fig.add_subplot(1, 3, 2)
    ax.bar(np.arange(1, K + 1), weights.levels, color="tab:orange")
    ax.set_xlabel("level k")
    ax.set_ylabel("weight")
    ax.set_title("level curves", fontsize=9)
    ax = fig.add_subplot(1, 3, 3)
    image = ax.imshow(weights.cells, aspect="auto", origin="lower", cmap="viridis",
                      extent=(-0.5, M - 0.5, 0.5, K + 0.5))
    ax.set_xlabel("radial curve j")
    ax.set_ylabel("level k")
    ax.set_title("(k, j) cells", fontsize=9)
    fig.colorbar(image, ax=ax)
    info = weights.meta
    default = (f"weights fitted on {info.get('source', '?')} (seed {info.get('seed', '?')}, "
               f"{info.get('n_subjects', '?')} subjects)" if info.get("kind", "fitted") == "fitted"
               else f"{info.get('kind')} weights")
    fig.suptitle(title if title is not None else default, fontsize=10)
    return fig


# --- the ablation and the robustness experiment ------------------------------------


def plot_ablation_grid(result):
    """Heatmap of retrieval accuracy over K x M, values written in the cells.

    Parameters
    ----------
    result : tprl.ablation.AblationResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    c = result.config
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    im = ax.imshow(result.grid, cmap="viridis", vmin=0, vmax=1, origin="lower")
    for a in range(result.grid.shape[0]):
        for b in range(result.grid.shape[1]):
            ax.text(b, a, f"{result.grid[a, b]:.2f}", ha="center", va="center", fontsize=8,
                    color="white" if result.grid[a, b] < 0.6 else "black")
    ax.set_xticks(range(len(c.lines_grid)), [str(m) for m in c.lines_grid])
    ax.set_yticks(range(len(c.levels_grid)), [str(k) for k in c.levels_grid])
    ax.set_xlabel("M, radial curves")
    ax.set_ylabel("K, levels")
    ax.set_title(f"Retrieval accuracy ({c.metric})", fontsize=10)
    fig.colorbar(im, ax=ax, label="1 - wrong / retrieved")
    fig.tight_layout()
    return fig


def plot_robustness(result):
    """Point displacement against each perturbation, three-polar vs unipolar (mean with std bars, and median).

    Parameters
    ----------
    result : tprl.robustness.RobustnessResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .robustness import REPRESENTATIONS, SETTING_TITLES

    plt = _pyplot()
    c = result.config
    panels = [(s, v) for s, v in (("landmarks", c.sigmas), ("noise", c.noise_sigmas), ("resolution", c.resolutions))
              if v]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), dpi=120, squeeze=False)
    styles = {"three_polar": ("tab:blue", "o", "three-polar"), "unipolar": ("tab:orange", "s", "unipolar")}
    xlabels = {"landmarks": "landmark displacement sigma (mm)", "noise": "vertex noise sigma (mm)",
               "resolution": f"target vertices (reference {c.resolutions[-1] if c.resolutions else '-'})"}
    for ax, (setting, values) in zip(axes[0], panels):
        for rep in REPRESENTATIONS:
            color, marker, label = styles[rep]
            stats = [result.displacement(setting, v, rep) for v in values]
            ax.errorbar(values, [d.mean for d in stats], yerr=[d.std for d in stats], color=color, marker=marker,
                        capsize=3, label=f"{label}, mean (std)")
            ax.plot(values, [d.median for d in stats], color=color, ls=":", marker=marker, mfc="none",
                    label=f"{label}, median")
        if setting == "landmarks":
            ax.plot(values, [result.landmark_shift[v] for v in values], color="0.5", ls="--",
                    label="landmark shift")
        ax.set_xlabel(xlabels[setting])
        ax.set_ylabel("mean 3PRL point displacement (mm)")
        ax.set_title(SETTING_TITLES[setting], fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8)
    fig.suptitle(f"3PRL robustness: {len(result.scans)} scans, {c.trials} trial(s)", fontsize=10)
    fig.tight_layout()
    return fig


# --- files --------------------------------------------------------------------------


def save_figure(fig, path, *, dpi: float | None = None, tight: bool = True) -> None:
    """Save a figure atomically (PNG, SVG or PDF by the extension) and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or path-like
        Ends in ``.png``, ``.svg`` or ``.pdf``; its folder must exist.
    dpi : float, optional
        Resolution of a PNG (and of the rasterized surfaces in SVG or PDF);
        the figure's own by default.
    tight : bool
        Crop the empty margin (``bbox_inches="tight"``); without it the picture
        is exactly the figure's size times ``dpi``.

    Raises
    ------
    ValueError
        If the extension is not one of :data:`FIGURE_FORMATS`.
    """
    import sys

    from .io import atomic_write

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"{path}: figures are written as .png, .svg or .pdf, got {path.suffix!r}")
    try:
        with atomic_write(path) as handle:
            fig.savefig(handle, format=fmt, dpi=dpi if dpi is not None else "figure",
                        bbox_inches="tight" if tight else None)
    finally:
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:  # a pyplot figure: drop it from pyplot's list (a no-op for the others)
            plt.close(fig)


# --- interactive --------------------------------------------------------------------


def _plotly():
    try:
        import plotly.graph_objects as go
    except ImportError as exc:
        raise ImportError("tprl.viz.interactive_view needs plotly, an optional extra: "
                          "pip install 'tprl[viz]' (or pip install plotly)") from exc
    return go


def _line_trace(go, polylines, *, name, color, width=3):
    """One Scatter3d of many polylines, separated by gaps (None)."""
    xs, ys, zs = [], [], []
    for P in polylines:
        if len(P) < 2:
            continue
        xs += [*P[:, 0], None]
        ys += [*P[:, 1], None]
        zs += [*P[:, 2], None]
    return go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", name=name, line=dict(color=color, width=width),
                        hoverinfo="skip")


def interactive_view(stages_or_mesh, descriptor=None, *, values=None, show_levels: bool = True,
                     show_radial: bool = True, view: str = "front", title: str | None = None):
    """A rotatable 3D view of a face for notebooks (plotly): the surface, curves, 3PRL and reference points.

    Parameters
    ----------
    stages_or_mesh : DescriptionStages or FaceMesh
        With stages, the face is coloured by the summed potential and its
        level curves, radial curves and C_e are drawn; a mesh alone is drawn
        gray with its landmarks.
    descriptor : Descriptor, optional
        Its 3PRL points are drawn (hover shows their (k, j) index).
    values : (n,) float64, optional
        Colour the face by this field instead.
    show_levels, show_radial : bool
        Draw the level curves and the radial curves (with stages).
    view : {"front", "axis"}
        The initial camera (see :func:`plot_potential`); the view can be turned with the mouse.
    title : str, optional

    Returns
    -------
    plotly.graph_objects.Figure

    Raises
    ------
    ImportError
        If plotly is not installed (``pip install 'tprl[viz]'``).
    TypeError
        If ``stages_or_mesh`` is neither.
    """
    from .descriptor import DescriptionStages

    if isinstance(stages_or_mesh, DescriptionStages):
        stages, mesh = stages_or_mesh, stages_or_mesh.mesh
    elif isinstance(stages_or_mesh, FaceMesh):
        stages, mesh = None, stages_or_mesh
    else:
        raise TypeError(f"stages_or_mesh must be DescriptionStages or a FaceMesh, got {type(stages_or_mesh).__name__}")
    if values is not None:
        values = _check_values(mesh, values)
    elif stages is not None:
        values = stages.potential
    go = _plotly()
    V, F = mesh.V, mesh.F
    surface = dict(x=V[:, 0], y=V[:, 1], z=V[:, 2], i=F[:, 0], j=F[:, 1], k=F[:, 2], name=mesh.name,
                   lighting=dict(ambient=0.45, diffuse=0.7, specular=0.05, roughness=0.9), hoverinfo="skip",
                   flatshading=False)
    if values is not None:
        surface.update(intensity=values, colorscale="Viridis", colorbar=dict(title="mm", len=0.6))
    else:
        surface.update(color="lightgray")
    traces = [go.Mesh3d(**surface)]
    if stages is not None and show_levels:
        traces.append(_line_trace(go, [P for pieces in stages.level_curves() for P in pieces],
                                  name="level curves", color="white"))
    if stages is not None and show_radial:
        traces.append(_line_trace(go, stages.radial.points, name="radial curves", color="orange"))
    if descriptor is not None:
        kk, jj = np.nonzero(descriptor.mask)
        P = descriptor.points[kk, jj]
        traces.append(go.Scatter3d(x=P[:, 0], y=P[:, 1], z=P[:, 2], mode="markers", name="3PRL points",
                                   marker=dict(size=2.5, color="red"),
                                   text=[f"k={k + 1}, j={j}" for k, j in zip(kk, jj)], hoverinfo="text"))
    names = [n for n in mesh.landmarks]
    if names:
        L = mesh.landmark_points(names)
        traces.append(go.Scatter3d(x=L[:, 0], y=L[:, 1], z=L[:, 2], mode="markers", name="landmarks",
                                   marker=dict(size=5, color="cyan", symbol="diamond", line=dict(color="black")),
                                   text=[_LANDMARK_LABELS.get(n, n) for n in names], hoverinfo="text"))
    camera = _view(mesh, stages.frame if stages is not None else None, view)
    if stages is not None:
        c = stages.frame.center
        traces.append(go.Scatter3d(x=[c[0]], y=[c[1]], z=[c[2]], mode="markers", name="C_e",
                                   marker=dict(size=5, color="black", symbol="x"), hoverinfo="name"))
    eye = 2.0 * camera.axis
    fig = go.Figure(traces)
    fig.update_layout(
        title=title or mesh.name, margin=dict(l=0, r=0, t=40, b=0), height=600,
        scene=dict(aspectmode="data", xaxis_visible=False, yaxis_visible=False, zaxis_visible=False,
                   camera=dict(eye=dict(x=eye[0], y=eye[1], z=eye[2]),
                               up=dict(x=camera.up[0], y=camera.up[1], z=camera.up[2]))),
        legend=dict(itemsizing="constant"),
    )
    return fig
