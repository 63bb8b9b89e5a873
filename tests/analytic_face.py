"""A face-like analytic height field with BU-3DFE's 83 points on it, for the reader tests.

Coordinates in mm: ``+x`` towards the subject's left, ``+y`` up, ``+z`` out of
the face (frontal).  The surface is an ellipsoidal cap with a nose (two
Gaussians: tip and bridge), eye sockets and lips; its nose tip (the highest
point in ``z``) is found numerically, so tests can measure the estimate's
error.  Rows 0-7 are the subject's right eye (row 0 inner corner, row 4 outer
corner), 8-15 the left eye, 16-35 the brows, 36-47 the nose, 48-67 the mouth,
68-82 the contour.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from tprl.io.rangegrid import grid_mesh
from tprl.mesh import FaceMesh


def height(x, y, *, nose=20.0, nose_y=-5.0, nose_width=7.0):
    """z of the face surface at (x, y), arrays of any shape; the nose tip Gaussian has height
    ``nose``, centre ``(0, nose_y)`` and width ``nose_width`` (mm)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    cap = 60.0 * np.sqrt(np.clip(1 - (x / 80) ** 2 - (y / 100) ** 2, 0, None)) - 60.0
    tip = nose * np.exp(-(x**2 / (2 * nose_width**2) + (y - nose_y) ** 2 / (2 * 8.0**2)))
    bridge = 9.0 * np.exp(-(x**2 / (2 * 6.0**2) + (y - 15) ** 2 / (2 * 14.0**2)))
    sockets = sum(-10.0 * np.exp(-((x - s) ** 2 / (2 * 12.0**2) + (y - 30) ** 2 / (2 * 8.0**2))) for s in (-32, 32))
    lips = 4.0 * np.exp(-(x**2 / (2 * 15.0**2) + (y + 42) ** 2 / (2 * 5.0**2)))
    return cap + tip + bridge + sockets + lips


def nose_tip(**shape) -> np.ndarray:
    """The surface's highest point in z, (3,)."""
    res = minimize(lambda p: -height(p[0], p[1], **shape), x0=[0.0, shape.get("nose_y", -5.0)],
                   method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12})
    x, y = res.x
    return np.array([x, y, float(height(x, y, **shape))])


def annotation_xy() -> np.ndarray:
    """(83, 2) positions of BU-3DFE's points in the (x, y) plane."""
    rows = []
    for cx, s in ((-30.0, 1.0), (30.0, -1.0)):  # right eye (x < 0), then left eye
        t = 2 * np.pi * np.arange(8) / 8
        rows += list(zip(cx + s * 14 * np.cos(t), 30 + 5 * np.sin(t)))  # j=0 inner, j=4 outer
    for sign in (-1.0, 1.0):  # right brow, then left brow
        x = sign * np.linspace(12, 48, 10)
        rows += list(zip(x, 44 + 3 * np.sin(np.linspace(0, np.pi, 10))))
    rows += [(-5, 22), (5, 22), (-8, 10), (8, 10), (-12, 0), (12, 0), (-17, -10), (17, -10),
             (-10, -16), (10, -16), (0, -18), (0, 5)]
    t = np.pi + 2 * np.pi * np.arange(12) / 12  # outer lip, from the right corner
    rows += list(zip(25 * np.cos(t), -42 + 9 * np.sin(t)))
    t = np.pi + 2 * np.pi * np.arange(8) / 8
    rows += list(zip(17 * np.cos(t), -42 + 3 * np.sin(t)))
    t = np.radians(np.linspace(150, 390, 15))  # contour: upper right, chin, upper left
    rows += list(zip(70 * np.cos(t), -5 + 80 * np.sin(t)))
    return np.array(rows, dtype=np.float64)


def annotation(**shape) -> np.ndarray:
    """(83, 3) points on the surface."""
    xy = annotation_xy()
    return np.column_stack([xy, height(xy[:, 0], xy[:, 1], **shape)])


def face_mesh(spacing: float = 1.0, **shape) -> FaceMesh:
    """The surface sampled on a grid of ``spacing`` mm, cropped to an ellipse."""
    x = np.arange(-75.0, 75.0 + 1e-9, spacing)
    y = np.arange(-90.0, 70.0 + 1e-9, spacing)
    X, Y = np.meshgrid(x, y)
    P = np.stack([X, Y, height(X, Y, **shape)], axis=-1)
    valid = (X / 80) ** 2 + (Y / 100) ** 2 < 0.95
    return grid_mesh(P, valid, name=f"analytic face ({spacing} mm)")
