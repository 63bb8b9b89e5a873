"""Figures: the face with its level curves, radial curves and 3PRL points (the paper's Fig. 2).

Matplotlib, off-screen (the Agg backend), PNG or SVG by the file extension.
The face is drawn in the frontal view of its own radial frame (looking along
the axis, "up" upwards), so that every face is shown the same way whatever
its pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_description", "plot_distance_matrix", "plot_retrieval_table", "save_figure"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _frontal(points, frame):
    """2-D frontal coordinates (horizontal, vertical) in the radial frame; the subject's right on the left."""
    X = np.asarray(points) - frame.center
    return np.stack([-(X @ frame.side), X @ frame.up], axis=-1)


def plot_description(stages, descriptor=None, *, ax=None, show_potential: bool = True,
                     show_levels: bool = True, show_radial: bool = True, title: str | None = None):
    """Draw a face with its level curves, radial curves, 3PRL points and reference points.

    Parameters
    ----------
    stages : tprl.descriptor.DescriptionStages
        From :func:`tprl.descriptor.describe_stages`.
    descriptor : tprl.descriptor.Descriptor, optional
        Its points are drawn if given.
    ax : matplotlib Axes, optional
        Draw into this; a new figure otherwise.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 7), dpi=120)
    else:
        fig = ax.figure
    mesh, frame = stages.mesh, stages.frame
    xy = _frontal(mesh.V, frame)
    normals = np.cross(mesh.V[mesh.F[:, 1]] - mesh.V[mesh.F[:, 0]], mesh.V[mesh.F[:, 2]] - mesh.V[mesh.F[:, 0]])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    shade = np.abs(normals @ frame.axis)
    facing = (normals @ frame.axis) * np.sign(np.median(normals @ frame.axis) or 1.0) > -0.2
    if show_potential:
        ax.tripcolor(xy[:, 0], xy[:, 1], mesh.F[facing], stages.potential, shading="gouraud", cmap="viridis", alpha=0.9)
    ax.tripcolor(xy[:, 0], xy[:, 1], mesh.F[facing], facecolors=shade[facing], cmap="gray", vmin=0, vmax=1.2,
                 alpha=0.35 if show_potential else 1.0, edgecolors="none")
    if show_levels:
        for pieces in stages.level_curves():
            for P in pieces:
                q = _frontal(P, frame)
                ax.plot(q[:, 0], q[:, 1], color="white", lw=0.6)
    if show_radial:
        for P in stages.radial.points:
            q = _frontal(P, frame)
            ax.plot(q[:, 0], q[:, 1], color="orange", lw=0.6)
    if descriptor is not None:
        q = _frontal(descriptor.points_valid(), frame)
        ax.scatter(q[:, 0], q[:, 1], s=6, color="red", zorder=5, label="3PRL points")
    refs = _frontal(mesh.landmark_points(stages.config.reference), frame)
    ax.scatter(refs[:, 0], refs[:, 1], s=40, marker="*", color="cyan", edgecolors="black", zorder=6,
               label="reference points")
    c = _frontal(frame.center[None], frame)
    ax.scatter(c[:, 0], c[:, 1], s=30, marker="x", color="black", zorder=6, label="C_e")
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    if title:
        ax.set_title(title, fontsize=9)
    return fig


def save_figure(fig, path) -> None:
    """Save a figure atomically (PNG or SVG by the extension) and close it."""
    from .io import atomic_write

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "svg", "pdf"):
        raise ValueError(f"{path}: figures are written as .png, .svg or .pdf, got {path.suffix!r}")
    plt = _pyplot()
    try:
        with atomic_write(path) as handle:
            fig.savefig(handle, format=fmt, bbox_inches="tight")
    finally:
        plt.close(fig)


def _draw_face(ax, mesh, center, frame_matrix):
    """A shaded frontal view of a mesh in a face's radial frame (rows up, side, axis)."""
    up, side, axis = np.asarray(frame_matrix)
    X = mesh.V - center
    x, y = -(X @ side), X @ up
    n = np.cross(mesh.V[mesh.F[:, 1]] - mesh.V[mesh.F[:, 0]], mesh.V[mesh.F[:, 2]] - mesh.V[mesh.F[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    facing = n @ axis
    facing = facing * (1.0 if np.median(facing) >= 0 else -1.0)
    keep = facing > 0
    ax.tripcolor(x, y, mesh.F[keep], facecolors=0.25 + 0.75 * facing[keep], cmap="gray", vmin=0, vmax=1,
                 edgecolors="none")
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_distance_matrix(matrix, infos, *, title: str | None = None):
    """The paper's Fig. 3: the distance matrix as a heatmap, scans grouped by subject as in Table 1.

    Parameters
    ----------
    matrix : tprl.distances.DistanceMatrix
    infos : sequence of ScanInfo
        In matrix order (subject by subject).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    D = np.asarray(matrix.values)
    n = len(D)
    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=120)
    im = ax.imshow(D, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=f"{matrix.metric} distance")
    subjects = [i.subject for i in infos]
    starts = [k for k in range(n) if k == 0 or subjects[k] != subjects[k - 1]]
    for s in starts[1:]:
        ax.axhline(s - 0.5, color="white", lw=1.2)
        ax.axvline(s - 0.5, color="white", lw=1.2)
    ticks = [f"{i.subject} {i.expression}" for i in infos]
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    fontsize = max(3, min(8, int(240 / max(n, 1))))
    ax.set_xticklabels(ticks, rotation=90, fontsize=fontsize)
    ax.set_yticklabels(ticks, fontsize=fontsize)
    ax.set_title(title or f"Distance matrix ({matrix.metric}), {n} scans", fontsize=10)
    fig.tight_layout()
    return fig


def plot_retrieval_table(retrieval, infos, meshes, descriptors, *, title: str | None = None):
    """The paper's Fig. 4: one row per query, the query then its retrieved faces; wrong ones framed in red.

    Parameters
    ----------
    retrieval : tprl.retrieval.RetrievalResult
    infos : sequence of ScanInfo
    meshes : sequence of FaceMesh
        The faces, in the same order.
    descriptors : sequence of Descriptor
        Their descriptors (the frames give each face's frontal view).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    queries = retrieval.queries
    width = 1 + max(len(q.retrieved) for q in queries)
    fig, axes = plt.subplots(len(queries), width, figsize=(1.5 * width, 1.7 * len(queries)), dpi=110,
                             squeeze=False)
    for row, q in zip(axes, queries):
        for ax in row:
            ax.set_axis_off()
        for col, k in enumerate((q.query, *q.retrieved)):
            ax = row[col]
            ax.set_axis_on()
            _draw_face(ax, meshes[k], descriptors[k].center, descriptors[k].frame)
            wrong = k in q.wrong
            color = "red" if wrong else ("black" if col == 0 else "0.7")
            for spine in ax.spines.values():
                spine.set_edgecolor(color)
                spine.set_linewidth(3 if wrong else 1)
            ax.set_title(("query " if col == 0 else "") + f"{infos[k].subject} {infos[k].expression}",
                         fontsize=7, color="red" if wrong else "black")
    fig.suptitle(title or f"Retrieval: {retrieval.errors} wrong of {retrieval.retrievals}", fontsize=10)
    fig.tight_layout()
    return fig
