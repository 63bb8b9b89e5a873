"""The commands on one face: ``geodesics-check``, ``preprocess``, ``landmarks``, ``describe``, ``compare``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..errors import ConfigError, TprlError
from .options import add_option_flags, given_options, int_list, landmarks_argument

__all__ = ["add_commands"]

#: The files ``tprl.io.read_mesh`` reads, for the help texts (written out: importing tprl.io takes numpy).
_MESH_FILES = ".obj .ply .off .stl .wrl, or a range image: Bosphorus .bnt, FRGC .abs .abs.gz"
#: Where a command finds the landmarks of a scan without --landmarks.
_BESIDE_HELP = ("by default the database's own file beside the scan, if there is one (F.bnd beside F.wrl, F.lm3 "
                "beside F.bnt)")


def add_commands(sub) -> None:
    """Register the single-face commands on the CLI's sub-parsers."""
    _add_geodesics_check(sub)
    _add_preprocess(sub)
    _add_landmarks(sub)
    _add_describe(sub)
    _add_compare(sub)


def _add_geodesics_check(sub):
    from ..config.geodesics import BUILTIN_SURFACES, METHODS

    p = sub.add_parser(
        "geodesics-check",
        help="compare the Dijkstra, heat and exact geodesics on a mesh",
        description="Run every geodesic method from the same sources and print the mean and max "
                    "relative error of each against libigl's exact geodesics (and against the "
                    "analytic truth on a built-in surface), with the time of each.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("mesh", nargs="?", type=Path, help=f"mesh file ({_MESH_FILES})")
    where.add_argument("--builtin", choices=BUILTIN_SURFACES,
                       help="a built-in surface with known geodesics instead of a file")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--sources", type=int_list, help="source vertex indices, e.g. 0,120,4000")
    src.add_argument("--landmarks", type=Path,
                     help="landmark file (rows 'x y z' or vertex indices); its points become the sources")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated methods to compare (default {','.join(METHODS)})")
    p.add_argument("--heat-time-factor", type=float, default=1.0,
                   help="heat method time step in units of the squared mean edge length (default 1)")
    p.add_argument("--json", type=Path, help="also write the result as JSON to this file")
    p.set_defaults(run=_run_geodesics_check,
                   unreachable_advice="every source must reach every vertex: check a mesh of one connected "
                                      "component (tprl preprocess keeps the face's)")


def _spread_vertices(V, k: int):
    """k vertices spread over the mesh by farthest-point sampling from vertex 0 (deterministic)."""
    import numpy as np

    chosen = [0]
    d = np.linalg.norm(V - V[0], axis=1)
    for _ in range(k - 1):
        chosen.append(int(d.argmax()))
        d = np.minimum(d, np.linalg.norm(V - V[chosen[-1]], axis=1))
    return np.array(chosen, dtype=np.int64)


def _run_geodesics_check(args):
    import numpy as np

    from ..geodesic_check import builtin_case, geodesics_check

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    truth = None
    truth_name = "truth"
    if args.builtin:
        V, F, sources, truth, truth_name = builtin_case(args.builtin)
        name = f"built-in {args.builtin}"
        if args.sources or args.landmarks:
            raise ConfigError("--sources and --landmarks apply to a mesh file, not to --builtin")
    else:
        from ..io import read_landmarks, read_mesh

        mesh = read_mesh(args.mesh)
        V, F, name = mesh.V, mesh.F, str(args.mesh)
        if args.landmarks:
            marks = read_landmarks(args.landmarks, mesh=mesh, names=None)
            sources = mesh.with_landmarks(marks).landmark_vertices(list(marks))
        elif args.sources:
            sources = np.array(args.sources, dtype=np.int64)
        else:
            sources = _spread_vertices(V, 3)
    result = geodesics_check(V, F, sources, methods=methods, truth=truth, truth_name=truth_name,
                             heat_time_factor=args.heat_time_factor, name=name)
    print(result.table())
    if args.json:
        from ..io import write_text_atomic

        write_text_atomic(args.json, json.dumps(result.to_dict(), indent=2) + "\n")
    return 0


#: The pre-processing options ``tprl preprocess`` has as flags (``--close-holes`` is its own: 0 keeps every hole).
_PREPROCESS_FLAGS = ("target_vertices", "target_edge_length", "remesh", "remesh_iterations", "crop_radius",
                     "crop_metric")


def _add_preprocess(sub):
    from ..config import config_options
    from ..config.preprocess import PreprocessConfig

    p = sub.add_parser(
        "preprocess",
        help="clean, fill holes and remesh a face scan",
        description="Pre-process a face scan as the paper does: clean it, keep the face's "
                    "component, close small holes and remesh it to a target vertex count "
                    "(the pre-processing of tprl describe and tprl study, whose defaults it has).",
    )
    p.add_argument("mesh", type=Path, help=f"input mesh file ({_MESH_FILES})")
    p.add_argument("-o", "--output", type=Path, required=True, help="output mesh file")
    p.add_argument("--landmarks", type=Path,
                   help=f"landmark file: BU-3DFE .bnd, Bosphorus .lm3, or rows '[name] x y z' (right eye outer, left "
                        f"eye outer, nose tip); {_BESIDE_HELP}")
    p.add_argument("--landmarks-out", type=Path, help="write the carried-over landmarks here")
    add_option_flags(p, config_options(PreprocessConfig), _PREPROCESS_FLAGS)
    p.add_argument("--close-holes", type=int,
                   help=f"close holes of up to this many boundary edges (default {PreprocessConfig().close_holes}; "
                        f"0 keeps every hole)")
    p.set_defaults(run=_run_preprocess)


def _landmarks_beside(mesh_path):
    """The database's landmark file beside the scan (printing which), or None."""
    from ..data.landmark_files import landmark_file_beside

    found = landmark_file_beside(mesh_path)
    if found is None:
        return None
    print(f"landmarks: {found.path} ({found.what})")
    return found.path


def _run_preprocess(args):
    from ..data.landmark_files import read_scan_landmarks
    from ..io import read_mesh, write_landmarks, write_mesh
    from ..preprocess import PreprocessConfig, preprocess

    start = time.perf_counter()
    mesh = read_mesh(args.mesh)
    landmarks = args.landmarks if args.landmarks is not None else _landmarks_beside(args.mesh)
    if landmarks is not None:
        mesh = mesh.with_landmarks(read_scan_landmarks(landmarks, mesh))
    options = given_options(args, _PREPROCESS_FLAGS)
    if args.close_holes is not None:
        options["close_holes"] = args.close_holes or None
    config = PreprocessConfig(**options)
    result = preprocess(mesh, config)
    write_mesh(args.output, result.mesh)
    if args.landmarks_out:
        write_landmarks(args.landmarks_out, result.mesh.landmarks)
    print(result.summary())
    print(f"wrote {args.output} ({result.mesh.n_vertices} vertices, {result.mesh.n_faces} faces) "
          f"in {time.perf_counter() - start:.2f} s")
    return 0


def _add_landmarks(sub):
    p = sub.add_parser(
        "landmarks",
        help="find the eye corners and the nose tip of a face from its geometry",
        description="Detect the three reference points (right eye outer corner, left eye outer corner, nose "
                    "tip) of a face scan in any pose by fitting the built-in average face, and write them as a "
                    "landmark file ('name x y z' rows) that --landmarks reads.  A mesh with no face, two faces, "
                    "or a face too incomplete to trust is refused with the reason.",
    )
    p.add_argument("mesh", type=Path, help=f"face mesh file ({_MESH_FILES}), in millimetres")
    p.add_argument("-o", "--output", type=Path, required=True, help="output landmark file (.txt)")
    p.add_argument("--figure", type=Path, help="also draw the face and the points found (.png, .svg or .pdf)")
    p.add_argument("--min-confidence", type=float, help="refuse detections below this confidence (default 0.5)")
    p.set_defaults(run=_run_landmarks)


def _run_landmarks(args):
    from ..io import read_mesh, write_landmarks
    from ..landmarks import DetectConfig, with_detected_landmarks

    start = time.perf_counter()
    if args.figure is not None and args.figure.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ConfigError(f"{args.figure}: --figure must end in .png, .svg or .pdf")
    config = DetectConfig() if args.min_confidence is None else DetectConfig(min_confidence=args.min_confidence)
    mesh, found = with_detected_landmarks(read_mesh(args.mesh), config)
    def draw():
        from ..mesh import FaceMesh
        from ..viz import plot_mesh

        shown = FaceMesh(mesh.V, mesh.F, found.points, mesh.name)
        return plot_mesh(shown, title=f"{args.mesh.name}: confidence {found.confidence:.2f}")

    _write_with_figure(lambda: write_landmarks(args.output, found.points), args.output, draw, args.figure)
    print(f"{args.mesh}: {found.summary()}")
    print(f"wrote {args.output} in {time.perf_counter() - start:.2f} s")
    return 0


#: The description options ``tprl describe`` has as flags.
_DESCRIBE_FLAGS = ("levels", "lines", "geodesic", "extract", "alpha", "representation", "axis", "eps", "eps_p")


def _add_describe(sub):
    from ..config import config_options
    from ..config.descriptor import DescriptorConfig
    from ..config.preprocess import RAW_OPTION, PreprocessConfig

    p = sub.add_parser(
        "describe",
        help="compute the 3PRL points of a face",
        description="Pre-process a face (unless --no-preprocess), compute its three-polar potential, "
                    "level curves and radial curves, and write their intersection points (3PRL) "
                    "to an .npz file with arrays points (K, M, 3) and mask (K, M), and the whole curves the "
                    "curve matchers compare: radial_curves (M, T, 3), radial_mask, level_curves (K, T, 3), "
                    "level_closed.  The defaults are tprl study's: the same file gives the same points.",
    )
    p.add_argument("mesh", type=Path, help=f"face mesh file ({_MESH_FILES})")
    p.add_argument("--landmarks", type=landmarks_argument,
                   help="landmark file: a BU-3DFE .bnd or Bosphorus .lm3 (the reference points as the study reads "
                        "them), or three rows 'x y z' (optionally preceded by a name): right eye outer corner, left "
                        f"eye outer corner, nose tip; {_BESIDE_HELP}; or 'auto' to detect them from the geometry "
                        "(recorded in the .npz's metadata as detected)")
    add_option_flags(p, {"raw": RAW_OPTION}, ("raw",))
    p.add_argument("-o", "--output", type=Path, required=True, help="output .npz")
    add_option_flags(p, config_options(DescriptorConfig), _DESCRIBE_FLAGS)
    p.add_argument("--unipolar", action="store_true",
                   help="levels of the nose-tip potential only (the unipolar baseline; with --axis surface "
                        "as the study's)")
    p.add_argument("--no-preprocess", action="store_true", help="use the mesh as it is")
    add_option_flags(p, config_options(PreprocessConfig), ("target_vertices",))
    p.add_argument("--figure", type=Path, help="also draw the face, curves and points (.png or .svg)")
    p.set_defaults(run=_run_describe,
                   unreachable_advice="drop --no-preprocess: the pre-processing keeps only the component that holds "
                                      "the landmarks")


def _run_describe(args):
    from ..config import config_options
    from ..descriptor import DescriptorConfig, describe_stages, descriptor_from_stages
    from ..pipeline import prepare_file, with_detection_record

    start = time.perf_counter()
    options = given_options(args, config_options(DescriptorConfig))
    if args.unipolar:
        options["reference"] = ("nose_tip",)
    config = DescriptorConfig(**options)
    if args.figure is not None and args.figure.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ConfigError(f"{args.figure}: --figure must end in .png, .svg or .pdf")
    raw = bool(args.raw)
    remeshing = given_options(args, ("target_vertices",))
    if args.no_preprocess and (raw or remeshing):
        raise ConfigError("--raw and --target-vertices are pre-processing options: they cannot go with "
                          "--no-preprocess")
    landmarks = args.landmarks if args.landmarks is not None else _landmarks_beside(args.mesh)
    if args.no_preprocess:  # without landmarks, prepare_file says what it looked for and what to give
        mesh, detected = prepare_file(args.mesh, landmarks, preprocess_config=False)
    else:
        mesh, detected = prepare_file(args.mesh, landmarks, raw=raw, **remeshing)
    if detected is not None:
        print(f"{args.mesh}: landmarks detected, {detected.summary()}")
    stages = describe_stages(mesh, config)
    descriptor = with_detection_record(descriptor_from_stages(stages), detected)
    def draw():
        from ..viz import plot_description

        return plot_description(stages, descriptor, title=f"{args.mesh.name}: K={config.levels}, M={config.lines}")

    _write_with_figure(lambda: descriptor.save(args.output), args.output, draw, args.figure)
    print(f"{args.output}: {descriptor.n_found} points found, {descriptor.n_missing} missing "
          f"(K={config.levels} x M={config.lines}) in {time.perf_counter() - start:.2f} s")
    return 0


def _write_with_figure(write, output: Path, draw, figure: Path | None) -> None:
    """``write()`` the output (atomically) and save ``draw()`` to ``figure``: both files or neither.

    The figure is drawn into a hidden file beside its target first, then the
    output is written, then the figure moved into place; a failure on the way
    leaves neither (an output written before the failure is removed).
    """
    if figure is None:
        write()
        return
    from ..viz import save_figure

    temp = figure.with_name(f".{figure.stem}.tmp-{os.getpid()}{figure.suffix}")
    try:
        save_figure(draw(), temp)
        write()
        try:
            os.replace(temp, figure)
        except OSError:
            output.unlink(missing_ok=True)
            raise
    finally:
        temp.unlink(missing_ok=True)


def _add_compare(sub):
    from ..config.distances import DESCRIPTOR_METRICS
    from ..config.normalization import SCORE_NORMS

    p = sub.add_parser(
        "compare",
        help="the distance between two described faces",
        description="Print the distance between two descriptors written by tprl describe, under a metric: "
                    "the paper's hausdorff, indexed, or a curve matcher (elastic_radial, elastic_levels, "
                    "indexed_weighted, fusion, fusion_learned; the fusions without --weights take the built-in "
                    "ones).",
    )
    p.add_argument("a", type=Path, help="a descriptor (.npz)")
    p.add_argument("b", type=Path, help="another descriptor (.npz)")
    p.add_argument("--metric", default="hausdorff", choices=DESCRIPTOR_METRICS, help="default hausdorff")
    p.add_argument("--weights", help="curve matchers: weights fitted by tprl fit-weights (W.npz), 'builtin' "
                                     "(shipped, fitted on built-in faces of seed 100) or 'upper' (default uniform; "
                                     "fusion and fusion_learned: builtin)")
    p.add_argument("--score-norm", default="none", choices=SCORE_NORMS,
                   help="normalize the distance by the two faces' distances to --cohort (tprl.normalization): "
                        "z (by A's), t (by B's), s (both), as (both, each face's --top-k nearest); default none")
    p.add_argument("--cohort", type=Path, nargs="+", metavar="C.npz",
                   help="descriptors of training faces (never of the subjects compared) for --score-norm")
    p.add_argument("--top-k", type=int, help="cohort faces each face's statistics use with --score-norm as")
    p.set_defaults(run=_run_compare)


def _run_compare(args):
    from ..descriptor import load_descriptor
    from ..distances import compare

    if args.score_norm == "none" and (args.cohort or args.top_k is not None):
        raise ConfigError("--cohort and --top-k are for --score-norm z, t, s or as")
    if args.score_norm != "none" and not args.cohort:
        raise ConfigError(f"--score-norm {args.score_norm} needs --cohort: descriptors of training faces")
    for path in (args.a, args.b, *(args.cohort or ())):
        if not path.is_file():
            raise TprlError(f"{path}: no such descriptor file")
    a, b = load_descriptor(args.a), load_descriptor(args.b)
    distance = compare(a, b, args.metric, weights=args.weights)
    if args.score_norm != "none":
        from ..normalization import normalize_scores

        cohort = [load_descriptor(path) for path in args.cohort]
        to_cohort = [[compare(face, c, args.metric, weights=args.weights) for c in cohort] for face in (a, b)]
        distance = normalize_scores([[distance]], [to_cohort[0]], [to_cohort[1]], args.score_norm,
                                    top_k=args.top_k)[0, 0]
    print(f"{distance:.6g}")
    return 0
