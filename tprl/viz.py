"""Figures: the face with its level curves, radial curves and 3PRL points (the paper's Fig. 2).

Matplotlib, off-screen (the Agg backend), PNG or SVG by the file extension.
The face is drawn in the frontal view of its own radial frame (looking along
the axis, "up" upwards), so that every face is shown the same way whatever
its pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_description", "save_figure"]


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
