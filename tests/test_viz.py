"""Figures: every figure function renders a picture of the expected size that is not blank; files; bad input."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from tprl import viz
from tprl.data.synthetic import synthetic_face, synthetic_population
from tprl.descriptor import describe, describe_stages
from tprl.distances import DistanceMatrix
from tprl.mesh import FaceMesh
from tprl.retrieval import paper_retrieval

#: Gray-level standard deviation below which a picture counts as blank (a white page has 0).
BLANK_STD = 8.0
DPI = 40


@pytest.fixture(scope="module")
def face():
    """A coarse built-in face (about 2,000 vertices), used as it is: it is clean and has its landmarks."""
    return synthetic_face(expression="HA", intensity=4, resolution=4.0).mesh


@pytest.fixture(scope="module")
def stages(face):
    return describe_stages(face, levels=6, lines=8)


@pytest.fixture(scope="module")
def descriptor(face):
    return describe(face, levels=6, lines=8)


@pytest.fixture(scope="module")
def study_like(face, descriptor):
    """What the study figures take: a 6 x 6 matrix, its scans (2 subjects x 3 expressions), a retrieval."""
    infos = synthetic_population(2).select(expressions=["NE", "HA", "SU"], intensities=[4]).infos
    subjects = np.array([i.subject for i in infos])
    rng = np.random.default_rng(7)
    D = rng.uniform(1.0, 2.0, (6, 6)) + 3.0 * (subjects[:, None] != subjects[None, :])
    D = (D + D.T) / 2
    np.fill_diagonal(D, 0.0)
    matrix = DistanceMatrix(D, tuple(f"{i.subject}_{i.expression}" for i in infos), "hausdorff")
    retrieval = paper_retrieval(D, subjects, [i.expression == "NE" for i in infos])
    return matrix, infos, retrieval, [face] * 6, [descriptor] * 6


FIGURES = {
    "mesh": lambda f, s, d, st: viz.plot_mesh(f),
    "mesh_edges_in_frame": lambda f, s, d, st: viz.plot_mesh(f, s.frame, edges=True, landmarks=False),
    "potential": lambda f, s, d, st: viz.plot_potential(f, s.potentials[2], s.frame, levels=5),
    "potential_at_levels_axis_view": lambda f, s, d, st: viz.plot_potential(
        f, s.potential, d, levels=s.levels.values, view="axis", colorbar=False),
    "potentials": lambda f, s, d, st: viz.plot_potentials(s),
    "reference_points": lambda f, s, d, st: viz.plot_reference_points(f, s, values=s.potential),
    "level_curves": lambda f, s, d, st: viz.plot_level_curves(s),
    "level_curves_gray": lambda f, s, d, st: viz.plot_level_curves(s, show_potential=False),
    "radial_curves": lambda f, s, d, st: viz.plot_radial_curves(s),
    "radial_curves_axis_view": lambda f, s, d, st: viz.plot_radial_curves(s, view="axis", show_potential=True),
    "description": lambda f, s, d, st: viz.plot_description(s, d, title="Fig. 2"),
    "description_bare": lambda f, s, d, st: viz.plot_description(s, show_potential=False, show_radial=False),
    "distance_matrix": lambda f, s, d, st: viz.plot_distance_matrix(st[0], st[1]),
    "retrieval_table": lambda f, s, d, st: viz.plot_retrieval_table(st[2], st[1], st[3], st[4]),
}


def _gray(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("L"), dtype=np.float64)


@pytest.mark.parametrize("name", FIGURES)
def test_figure_renders_at_its_size_and_is_not_blank(name, face, stages, descriptor, study_like, tmp_path):
    fig = FIGURES[name](face, stages, descriptor, study_like)
    width, height = fig.get_size_inches() * DPI
    path = tmp_path / f"{name}.png"
    viz.save_figure(fig, path, dpi=DPI, tight=False)
    with Image.open(path) as image:
        assert image.format == "PNG"
        assert abs(image.width - width) <= 1 and abs(image.height - height) <= 1, image.size
    gray = _gray(path)
    assert gray.std() > BLANK_STD
    assert (gray < 200).mean() > 0.05  # a good part of the picture is drawn, not a few pixels


def test_blank_figure_fails_the_check(tmp_path):
    from matplotlib.figure import Figure

    viz.save_figure(Figure(figsize=(3, 2)), tmp_path / "blank.png", dpi=DPI, tight=False)
    assert _gray(tmp_path / "blank.png").std() < BLANK_STD


def test_tight_crop_keeps_about_the_figure_size(stages, descriptor, tmp_path):
    fig = viz.plot_description(stages, descriptor)
    full = fig.get_size_inches() * DPI
    viz.save_figure(fig, tmp_path / "tight.png", dpi=DPI)
    with Image.open(tmp_path / "tight.png") as image:
        size = np.array(image.size)
    # the content's bounding box plus matplotlib's 0.1-inch pad on each side
    assert np.all(size >= 0.5 * full) and np.all(size <= full + 0.2 * DPI + 1), (size, full)


def test_svg_and_pdf(stages, descriptor, tmp_path):
    viz.save_figure(viz.plot_description(stages, descriptor), tmp_path / "fig2.svg")
    root = ET.parse(tmp_path / "fig2.svg").getroot()
    assert root.tag.endswith("svg") and float(root.get("width").rstrip("pt")) > 100
    text = (tmp_path / "fig2.svg").read_text()
    assert "<image" in text  # the shaded surface, rasterized
    assert text.count("<path") > 20  # curves and markers stay vector
    viz.save_figure(viz.plot_level_curves(stages), tmp_path / "levels.PDF")
    assert (tmp_path / "levels.PDF").read_bytes().startswith(b"%PDF")


def test_bad_extension_writes_nothing(stages, tmp_path):
    with pytest.raises(ValueError, match=r"\.png, \.svg or \.pdf, got '\.jpg'"):
        viz.save_figure(viz.plot_level_curves(stages), tmp_path / "fig.jpg")
    with pytest.raises(ValueError, match="got ''"):
        viz.save_figure(viz.plot_level_curves(stages), tmp_path / "fig")
    assert list(tmp_path.iterdir()) == []


def test_failed_save_leaves_the_old_file(stages, tmp_path, monkeypatch):
    path = tmp_path / "fig.png"
    path.write_bytes(b"old")
    fig = viz.plot_level_curves(stages)

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        viz.save_figure(fig, path)
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_figures_stay_out_of_pyplot(face, stages):
    plt = viz._pyplot()
    before = plt.get_fignums()
    viz.plot_mesh(face)
    viz.plot_potentials(stages)
    assert plt.get_fignums() == before


def test_save_figure_closes_a_pyplot_figure(tmp_path):
    plt = viz._pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    viz.save_figure(fig, tmp_path / "line.png")
    assert fig.number not in plt.get_fignums()


def test_draw_into_given_axes(stages, descriptor):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4))
    left, right = fig.subplots(1, 2)
    assert viz.plot_radial_curves(stages, ax=left) is fig
    assert viz.plot_description(stages, descriptor, ax=right) is fig
    assert len(left.collections) >= 2 and len(right.collections) >= 3


def _rotation(rng):
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


@pytest.mark.parametrize("view", viz.VIEWS)
def test_the_picture_does_not_depend_on_the_pose(face, rng, view):
    """A rigid motion of the face (and so of its landmarks) gives the same picture coordinates."""
    R, t = _rotation(rng), rng.normal(scale=50.0, size=3)
    moved = FaceMesh(face.V @ R.T + t, face.F, {k: R @ p + t for k, p in face.landmarks.items()}, face.name)
    a = viz._view(face, None, view).project(face.V)
    b = viz._view(moved, None, view).project(moved.V)
    np.testing.assert_allclose(a, b, atol=1e-8)
    s, s_moved = describe_stages(face, levels=3, lines=4), describe_stages(moved, levels=3, lines=4)
    np.testing.assert_allclose(viz._view(face, s, view).project(face.V),
                               viz._view(moved, s_moved, view).project(moved.V), atol=1e-6)


def test_front_view_turns_the_frame_about_its_side(face, stages):
    axis_view = viz._view(face, stages.frame, "axis")
    front = viz._view(face, stages.frame, "front")
    np.testing.assert_allclose(axis_view.side, stages.frame.side)
    np.testing.assert_allclose(front.side, stages.frame.side)
    M = np.stack([front.up, front.side, front.axis])
    np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(M) > 0
    # the reference triangle's normal leans upwards: the front view looks more horizontally than the axis
    tilt = np.degrees(np.arccos(np.clip(front.axis @ stages.frame.axis, -1, 1)))
    assert 5 < tilt < 60


def test_frame_as_center_and_matrix(face, descriptor):
    a = viz._view(face, descriptor, "axis")
    b = viz._view(face, (descriptor.center, descriptor.frame), "axis")
    np.testing.assert_allclose(a.project(face.V), b.project(face.V))


def test_default_view_without_landmarks_looks_along_z():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    mesh = FaceMesh(V, np.array([[0, 1, 2]]))
    xy = viz._view(mesh, None, "axis").project(V)
    np.testing.assert_allclose(xy - xy[0], V[:, :2])  # x to the right, y up


def test_bad_input(face, stages):
    with pytest.raises(ValueError, match=rf"values must be a \({face.n_vertices},\) array"):
        viz.plot_potential(face, np.zeros(5))
    with pytest.raises(TypeError, match="mesh must be a FaceMesh, got ndarray"):
        viz.plot_potential(face.V, np.zeros(face.n_vertices))
    with pytest.raises(TypeError, match="frame must be a RadialFrame"):
        viz.plot_mesh(face, frame="front")
    with pytest.raises(ValueError, match=r"needs a \(3,\) center and a \(3, 3\) matrix"):
        viz.plot_mesh(face, frame=(np.zeros(3), np.eye(2)))
    with pytest.raises(ValueError, match="view must be one of front, axis; got 'side'"):
        viz.plot_level_curves(stages, view="side")
    with pytest.raises(ValueError, match="levels must be a positive number"):
        viz.plot_potential(face, stages.potential, levels=0)
    with pytest.raises(ValueError, match="no landmark 'chin'"):
        viz.plot_reference_points(face, names=["chin"])
    with pytest.raises(TypeError, match="stages must be DescriptionStages"):
        viz.plot_level_curves(face)
    with pytest.raises(ValueError, match="infos must describe the 6 scans"):
        viz.plot_distance_matrix(DistanceMatrix(np.zeros((6, 6)), ("a",) * 6, "x"), [])


def test_non_finite_values_are_drawn_gray(face, tmp_path):
    values = face.V[:, 1].copy()
    values[: face.n_vertices // 3] = np.inf
    viz.save_figure(viz.plot_potential(face, values, levels=3), tmp_path / "inf.png", dpi=DPI)
    assert _gray(tmp_path / "inf.png").std() > BLANK_STD


def test_interactive_view(face, stages, descriptor):
    go = pytest.importorskip("plotly.graph_objects")
    fig = viz.interactive_view(stages, descriptor)
    assert isinstance(fig, go.Figure)
    names = [t.name for t in fig.data]
    assert names == [face.name, "level curves", "radial curves", "3PRL points", "landmarks", "C_e"]
    mesh_trace = fig.data[0]
    assert len(mesh_trace.x) == face.n_vertices and len(mesh_trace.i) == face.n_faces
    assert len(fig.data[3].x) == descriptor.n_found
    bare = viz.interactive_view(face, values=face.V[:, 2], show_levels=False)
    assert [t.type for t in bare.data] == ["mesh3d", "scatter3d"]
    with pytest.raises(TypeError, match="DescriptionStages or a FaceMesh"):
        viz.interactive_view(face.V)


def test_interactive_view_without_plotly(stages, monkeypatch):
    monkeypatch.setitem(sys.modules, "plotly", None)
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    with pytest.raises(ImportError, match=r"pip install 'tprl\[viz\]'"):
        viz.interactive_view(stages)


def test_a_database_scale_matrix_is_labelled_by_subject(face):
    infos = synthetic_population(20).infos           # 20 subjects x 25 scans = 500 scans
    n = len(infos)
    D = np.abs(np.subtract.outer(np.arange(n), np.arange(n))).astype(float)
    fig = viz.plot_distance_matrix(DistanceMatrix(D, tuple(i.key for i in infos), "hausdorff"), infos)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == list(dict.fromkeys(i.subject for i in infos))
    np.testing.assert_allclose(ax.get_xticks(), 12.0 + 25.0 * np.arange(20))   # the middle of each block


def test_the_retrieval_table_can_show_the_first_queries_and_ranks(study_like, tmp_path):
    _, infos, retrieval, meshes, descriptors = study_like
    fig = viz.plot_retrieval_table(retrieval, infos, meshes, descriptors, max_queries=1, max_rank=1)
    drawn = [ax for ax in fig.axes if ax.get_title()]
    assert len(drawn) == 2                                   # one query and its first retrieved face
    assert "first 1 of 2 queries; ranks 1-1 of 2 shown" in fig._suptitle.get_text()
    assert f"{retrieval.errors} wrong of {retrieval.retrievals}" in fig._suptitle.get_text()
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="max_rank must be a positive integer or None"):
            viz.plot_retrieval_table(retrieval, infos, meshes, descriptors, max_rank=bad)
