"""A face population drawn from the Surrey Face Model (optional extra ``tprl[sfm]``).

The Surrey Face Model (SFM; Huber et al., VISAPP 2016) is a PCA shape model
learned from 169 real scans, with six expression blendshapes.  Its files are
free for non-commercial use only and are not part of tprl: the functions here
take the folder holding them as ``sfm_dir`` or from the environment variable
``TPRL_SFM_DIR``, and read them with the ``eos-py`` package
(``pip install 'tprl[sfm]'``).

:func:`sfm_population` lays a population out as BU-3DFE does (see
:mod:`tprl.data.population`): subject ``i`` has identity coefficients
``alpha ~ N(0, 1)`` (63 of them, drawn from ``(seed, i)``), its neutral face
is ``mean + basis @ (alpha * sqrt(eigenvalues))``, and an expression at level
``k`` adds ``w_k * blendshape`` with ``w_k`` = 0.25, 0.5, 0.75, 1.0.  The
blendshapes anger, disgust, fear, happiness, sadness, surprise are BU-3DFE's
AN DI FE HA SA SU.

Coordinates.  The SFM is in millimetres and already uses tprl's convention
(checked on the mean face): x towards the subject's left (the right outer eye
corner, vertex 177, has x = -46), y up (forehead at y = +105, chin at -80),
z towards the viewer (the nose tip, vertex 114, is the most prominent point,
z = +3.3; the triangles are counter-clockwise seen from +z).  No transform is
applied.

Landmarks are model vertices: the folder's README gives 177 (right eye outer
corner), 610 (left eye outer corner) and 114 (nose tip); ``ibug_to_sfm.txt``
gives the inner eye corners (ibug 40 -> 181, ibug 43 -> 614) and the points
from which the 83-row BU-3DFE-style annotation is built (see
:func:`annotation_vertices`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import igl
import numpy as np
from scipy.spatial import cKDTree

from ..errors import TprlError
from ..mesh import FaceMesh
from .artifacts import Artifacts
from .population import INTENSITY_WEIGHTS, generated_scan, population_infos, population_rng, subject_ids, subject_index
from .scan import FaceDataset, FaceScan, ScanInfo
from .synthetic import average_face_outline

__all__ = [
    "SFM_ENV",
    "SHAPE_FILE",
    "BLENDSHAPES_FILE",
    "LANDMARKS_FILE",
    "BLENDSHAPE_CODES",
    "LANDMARK_VERTICES",
    "SurreyFaceModel",
    "sfm_folder",
    "load_sfm",
    "annotation_vertices",
    "comparable_region",
    "sfm_population",
]

#: Environment variable naming the Surrey Face Model folder.
SFM_ENV = "TPRL_SFM_DIR"
SHAPE_FILE = "sfm_shape_3448.bin"
BLENDSHAPES_FILE = "expression_blendshapes_3448.bin"
LANDMARKS_FILE = "ibug_to_sfm.txt"
_FILES = (SHAPE_FILE, BLENDSHAPES_FILE, LANDMARKS_FILE)

#: The SFM's blendshape names and BU-3DFE's expression codes.
BLENDSHAPE_CODES = {"anger": "AN", "disgust": "DI", "fear": "FE", "happiness": "HA", "sadness": "SA", "surprise": "SU"}

#: Named landmarks as SFM vertex indices (the first three from the folder's README,
#: the inner eye corners from ``ibug_to_sfm.txt``: ibug 40 and 43).
LANDMARK_VERTICES = {
    "right_eye_outer": 177, "left_eye_outer": 610, "nose_tip": 114,
    "right_eye_inner": 181, "left_eye_inner": 614,
}

_INSTALL_HINT = "pip install 'tprl[sfm]'"
# ibug points used to build the annotation (see annotation_vertices)
_IBUG_NEEDED = {9, *range(18, 49), *range(49, 61), 62, 63, 64, 66, 67, 68} - {29, 31}


def _import_eos():
    try:
        import eos  # noqa: PLC0415 - an optional dependency, imported when needed
    except ImportError as exc:
        raise ImportError(
            f"the Surrey Face Model needs the eos-py package, which is not installed: {_INSTALL_HINT}"
        ) from exc
    return eos


def sfm_folder(sfm_dir=None) -> Path:
    """The Surrey Face Model folder: ``sfm_dir``, else ``$TPRL_SFM_DIR``, checked for its files.

    Parameters
    ----------
    sfm_dir : str or path-like, optional

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        If neither ``sfm_dir`` nor ``TPRL_SFM_DIR`` is given.
    FileNotFoundError
        If the folder, or one of its files, is missing (the message names it).
    """
    where = "sfm_dir"
    if sfm_dir is None:
        sfm_dir = os.environ.get(SFM_ENV) or None
        where = f"${SFM_ENV}"
    if sfm_dir is None:
        raise ValueError(
            f"no Surrey Face Model folder given: pass sfm_dir=... or set the environment variable {SFM_ENV} "
            f"to the folder holding {', '.join(_FILES)}"
        )
    folder = Path(sfm_dir).expanduser()
    if not folder.is_dir():
        raise FileNotFoundError(
            f"Surrey Face Model folder {folder} (from {where}) does not exist; pass sfm_dir=... "
            f"or set {SFM_ENV} to the folder holding {', '.join(_FILES)}"
        )
    for name in _FILES:
        if not (folder / name).is_file():
            raise FileNotFoundError(
                f"Surrey Face Model file {folder / name} is missing (folder from {where}); "
                f"the folder must hold {', '.join(_FILES)}"
            )
    return folder


@dataclass(frozen=True, eq=False)
class SurreyFaceModel:
    """The Surrey Face Model as plain arrays.

    Attributes
    ----------
    mean : (n, 3) float64
        The mean face (mm).
    basis : (3 n, k) float64
        PCA basis scaled by the square roots of the eigenvalues: a face is
        ``mean + (basis @ alpha).reshape(n, 3)`` with ``alpha ~ N(0, 1)``.
    F : (m, 3) int64
        Triangles.
    blendshapes : mapping of str to (n, 3) float64
        Full-intensity displacement of each expression, by BU-3DFE code.
    ibug : mapping of int to int
        ibug 68-point landmark number -> vertex index (``ibug_to_sfm.txt``).
    folder : Path
    """

    mean: np.ndarray
    basis: np.ndarray
    F: np.ndarray
    blendshapes: Mapping[str, np.ndarray]
    ibug: Mapping[int, int]
    folder: Path

    @property
    def n_vertices(self) -> int:
        return len(self.mean)

    @property
    def n_components(self) -> int:
        return self.basis.shape[1]

    def shape(self, alpha) -> np.ndarray:
        """Vertices (n, 3) of the neutral face with identity coefficients ``alpha`` (k,)."""
        alpha = np.asarray(alpha, dtype=np.float64)
        if alpha.shape != (self.n_components,):
            raise ValueError(f"alpha must have shape ({self.n_components},), got {alpha.shape}")
        return self.mean + (self.basis @ alpha).reshape(-1, 3)


def load_sfm(sfm_dir=None) -> SurreyFaceModel:
    """Read the Surrey Face Model (shape model, blendshapes, ibug mapping) with eos.

    Parameters
    ----------
    sfm_dir : str or path-like, optional
        The folder; ``$TPRL_SFM_DIR`` if not given.

    Returns
    -------
    SurreyFaceModel

    Raises
    ------
    ImportError
        If eos-py is not installed (``pip install 'tprl[sfm]'``).
    ValueError, FileNotFoundError
        See :func:`sfm_folder`.
    TprlError
        If a file cannot be read (the message names it).
    """
    folder = sfm_folder(sfm_dir)
    eos = _import_eos()
    shape_path, blend_path = folder / SHAPE_FILE, folder / BLENDSHAPES_FILE
    try:
        shape_model = eos.morphablemodel.load_model(str(shape_path)).get_shape_model()
    except (RuntimeError, ValueError) as exc:
        raise TprlError(f"{shape_path}: cannot read the Surrey Face Model shape model: {exc}") from exc
    try:
        blendshapes = eos.morphablemodel.load_blendshapes(str(blend_path))
    except (RuntimeError, ValueError) as exc:
        raise TprlError(f"{blend_path}: cannot read the expression blendshapes: {exc}") from exc
    mean = np.asarray(shape_model.get_mean(), dtype=np.float64).reshape(-1, 3)
    basis = np.asarray(shape_model.get_rescaled_pca_basis(), dtype=np.float64)
    F = np.asarray(shape_model.get_triangle_list(), dtype=np.int64)
    shapes = {}
    for b in blendshapes:
        if b.name not in BLENDSHAPE_CODES:
            raise TprlError(f"{blend_path}: unexpected blendshape {b.name!r}; expected {', '.join(BLENDSHAPE_CODES)}")
        D = np.asarray(b.deformation, dtype=np.float64)
        if D.shape != (mean.size,):
            raise TprlError(f"{blend_path}: blendshape {b.name!r} has {D.size} values, the model {mean.size}")
        shapes[BLENDSHAPE_CODES[b.name]] = D.reshape(-1, 3)
    missing = sorted(set(BLENDSHAPE_CODES.values()) - set(shapes))
    if missing:
        raise TprlError(f"{blend_path}: no blendshape for {', '.join(missing)}")
    ibug = _read_ibug_mapping(folder / LANDMARKS_FILE)
    bad = {k: v for k, v in ibug.items() if not 0 <= v < len(mean)}
    if bad:
        k = min(bad)
        raise TprlError(
            f"{folder / LANDMARKS_FILE}: ibug point {k} maps to vertex {bad[k]}, beyond the model's {len(mean)}"
        )
    for arr in (mean, basis, F, *shapes.values()):
        arr.flags.writeable = False
    return SurreyFaceModel(mean, basis, F, {c: shapes[c] for c in BLENDSHAPE_CODES.values()}, ibug, folder)


def _read_ibug_mapping(path: Path) -> dict[int, int]:
    """The ``[landmark_mappings]`` table of ``ibug_to_sfm.txt`` (TOML ``k = v`` lines, # comments)."""
    mapping = {}
    section = None
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        if text.startswith("["):
            section = text.strip("[] ")
            continue
        if section != "landmark_mappings":
            continue
        match = re.fullmatch(r'"?(\d+)"?\s*=\s*(\d+)', text)
        if not match:
            raise TprlError(f"{path}, line {number}: expected 'ibug_number = vertex_index', got {text!r}")
        mapping[int(match.group(1))] = int(match.group(2))
    if not mapping:
        raise TprlError(f"{path}: no [landmark_mappings] entries")
    return mapping


def annotation_vertices(model: SurreyFaceModel) -> np.ndarray:
    """The SFM vertex of each of the 83 BU-3DFE-style annotation rows.

    Rows with an ibug equivalent use its vertex (eye corners and lids, outer
    and inner lips, nostrils and subnasale, chin: 37 rows; the inner mouth
    corners, which ibug does not define on the SFM, are the mouth corners).  The others are the
    vertex of the mean face nearest to a point built from ibug points: the
    middle of each lid between two ibug lid points, the upper and lower edge
    of each brow (its ibug centre line moved 3 mm up or down), the sides of the
    nose (between the bridge and the inner eye corner, beside the dorsum,
    beside the alae), and the face contour (15 points on an ellipse from the
    outer eye corners' height round the chin, ibug 9, nearest among the
    vertices that face the viewer).  See :data:`tprl.data.synthetic.ANNOTATION_GROUPS`
    for the row layout.

    Parameters
    ----------
    model : SurreyFaceModel

    Returns
    -------
    (83,) int64

    Raises
    ------
    TprlError
        If the ibug mapping lacks a point the annotation needs.
    """
    V = model.mean
    missing = sorted(_IBUG_NEEDED - set(model.ibug))
    if missing:
        raise TprlError(f"{model.folder / LANDMARKS_FILE}: no vertex for ibug point {missing[0]}, "
                        "which the 83-point annotation needs")
    ib = model.ibug

    def p(k):
        return V[ib[k]]

    front = np.flatnonzero(_front_facing(V, model.F, 0.2))
    tree = cKDTree(V[front])

    def near(point):
        return int(front[tree.query(point)[1]])

    up, down = np.array([0.0, 3.0, 0.0]), np.array([0.0, -3.0, 0.0])
    rows = np.zeros(83, dtype=np.int64)
    # eyes: inner corner, three upper-lid points, outer corner, three lower-lid points
    rows[0:8] = [ib[40], ib[39], near((p(39) + p(38)) / 2), ib[38], ib[37], ib[42], near((p(42) + p(41)) / 2), ib[41]]
    rows[8:16] = [ib[43], ib[44], near((p(44) + p(45)) / 2), ib[45], ib[46], ib[47], near((p(47) + p(48)) / 2), ib[48]]
    # brows: upper edge from the inner to the outer end, lower edge back
    right_brow = [22, 21, 20, 19, 18]
    left_brow = [23, 24, 25, 26, 27]
    rows[16:26] = [near(p(k) + up) for k in right_brow] + [near(p(k) + down) for k in right_brow[::-1]]
    rows[26:36] = [near(p(k) + up) for k in left_brow] + [near(p(k) + down) for k in left_brow[::-1]]
    # nose: down the right side, along the nostrils, up the left side
    rows[36:39] = [near((p(28) + p(40)) / 2), near(p(30) + np.array([-9.0, 3.0, -4.0])),
                   near(p(32) + np.array([-3.0, 9.0, 0.0]))]
    rows[39:42] = [near(p(36) + np.array([3.0, 9.0, 0.0])), near(p(30) + np.array([9.0, 3.0, -4.0])),
                   near((p(28) + p(43)) / 2)]
    rows[42:48] = [ib[32], ib[33], near((p(33) + p(34)) / 2), near((p(34) + p(35)) / 2), ib[35], ib[36]]
    # lips: outer loop from the right corner, inner loop (inner corners at the mouth corners)
    rows[48:60] = [ib[k] for k in range(49, 61)]
    rows[60:68] = [ib[49], ib[62], ib[63], ib[64], ib[55], ib[66], ib[67], ib[68]]
    # contour: an ellipse from the right side at eye height round the chin to the left side
    eye_y = (p(37)[1] + p(46)[1]) / 2
    half_width = 1.45 * (p(46)[0] - p(37)[0]) / 2
    drop = eye_y - p(9)[1]
    angles = np.linspace(np.pi, 2 * np.pi, 15)
    targets = np.stack([half_width * np.cos(angles), eye_y + drop * np.sin(angles)], axis=1)
    tree2 = cKDTree(V[front, :2])
    rows[68:83] = front[tree2.query(targets)[1]]
    rows[75] = ib[9]
    return rows


def _front_facing(V, F, min_z):
    """Which vertices have a normal with z component above ``min_z``."""
    N = igl.per_vertex_normals(V, F)
    return np.nan_to_num(N[:, 2]) > min_z


def comparable_region(model: SurreyFaceModel) -> np.ndarray:
    """The SFM vertices on the part of the face the synthetic faces cover.

    The synthetic face is a frontal mask (forehead to chin, cheek to cheek);
    the SFM also wraps round the sides of the head.  The region is the set of
    vertices of the SFM mean face that face the viewer (normal z > 0) and
    whose frontal projection ``(x, y)``, relative to the nose tip, lies inside
    the outline of the average synthetic face, relative to its nose tip.

    Parameters
    ----------
    model : SurreyFaceModel

    Returns
    -------
    (n,) bool
    """
    from matplotlib.path import Path as Polygon  # noqa: PLC0415 - matplotlib is slow to import

    outline = average_face_outline()
    V = model.mean - model.mean[LANDMARK_VERTICES["nose_tip"]]
    inside = Polygon(outline).contains_points(V[:, :2])
    return inside & _front_facing(model.mean, model.F, 0.0)


def sfm_population(subjects: int = 6, *, sfm_dir=None, seed: int = 0, artifacts=None) -> FaceDataset:
    """A population of Surrey Face Model faces, in BU-3DFE's layout.

    Parameters
    ----------
    subjects : int
        Number of subjects (at least 1), 25 scans each.
    sfm_dir : str or path-like, optional
        The model folder; ``$TPRL_SFM_DIR`` if not given.
    seed : int
        Decides the subject ids (sex letters), identity coefficients and artifacts.
    artifacts : Artifacts or mapping, optional
        Scanner artifacts added to every scan (each scan its own draw).

    Returns
    -------
    FaceDataset
        Scans generated when indexed: ``mesh`` with 3,448 vertices (without
        artifacts), landmarks :data:`LANDMARK_VERTICES`, an (83, 3) annotation.

    Raises
    ------
    ImportError
        If eos-py is missing (``pip install 'tprl[sfm]'``).
    ValueError, FileNotFoundError
        If no folder is given, or it or one of its files is missing.
    """
    ids = subject_ids(subjects, seed)
    artifacts = Artifacts.coerce(artifacts)
    model = load_sfm(sfm_dir)
    rows = annotation_vertices(model)
    source = f"sfm(seed={seed})"
    alphas = {sid: population_rng(seed, subject_index(sid), "sfm-identity").standard_normal(model.n_components)
              for sid in ids}

    def load(info: ScanInfo) -> FaceScan:
        V = model.shape(alphas[info.subject])
        if info.intensity:
            V = V + INTENSITY_WEIGHTS[info.intensity] * model.blendshapes[info.expression]
        landmarks = {name: V[i] for name, i in LANDMARK_VERTICES.items()}
        mesh = FaceMesh(V, model.F, landmarks, f"{source} {info.key}")
        return generated_scan(info, mesh, V[rows], artifacts, seed)

    name = f"Surrey Face Model population (seed {seed}, {len(ids)} subjects)"
    return FaceDataset(population_infos(ids, source), load, name=name)
