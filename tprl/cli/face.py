"""The commands on one face: ``geodesics-check``, ``preprocess``, ``landmarks``, ``describe``, ``compare``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..errors import TprlError
from ..mesh import FaceMesh
from .options import alpha_option, int_list, landmarks_argument

__all__ = ["add_commands"]


def add_commands(sub) -> None:
    """Register the single-face commands on the CLI's sub-parsers."""
    _add_geodesics_check(sub)
    _add_preprocess(sub)
    _add_landmarks(sub)
    _add_describe(sub)
    _add_compare(sub)

def _add_geodesics_check(sub):
    from ..geodesic_check import BUILTIN_SURFACES
    from ..geodesics import METHODS

    p = sub.add_parser(
        "geodesics-check",
        help="compare the Dijkstra, heat and exact geodesics on a mesh",
        description="Run every geodesic method from the same sources and print the mean and max "
                    "relative error of each against libigl's exact geodesics (and against the "
                    "analytic truth on a built-in surface), with the time of each.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("mesh", nargs="?", type=Path, help="mesh file (.obj .ply .off .stl .wrl)")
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
    p.set_defaults(run=_run_geodesics_check)


def _spread_vertices(V, k: int):
    """k vertices spread over the mesh by farthest-point sampling from vertex 0 (deterministic)."""
    chosen = [0]
    d = np.linalg.norm(V - V[0], axis=1)
    for _ in range(k - 1):
        chosen.append(int(d.argmax()))
        d = np.minimum(d, np.linalg.norm(V - V[chosen[-1]], axis=1))
    return np.array(chosen, dtype=np.int64)


def _run_geodesics_check(args):
    from ..geodesic_check import builtin_case, geodesics_check

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    truth = None
    truth_name = "truth"
    if args.builtin:
        V, F, sources, truth, truth_name = builtin_case(args.builtin)
        name = f"built-in {args.builtin}"
        if args.sources or args.landmarks:
            raise ValueError("--sources and --landmarks apply to a mesh file, not to --builtin")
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


def _add_preprocess(sub):
    p = sub.add_parser(
        "preprocess",
        help="clean, fill holes and remesh a face scan",
        description="Pre-process a face scan as the paper does: clean it, keep the face's "
                    "component, close small holes and remesh it to a target vertex count.",
    )
    p.add_argument("mesh", type=Path, help="input mesh file")
    p.add_argument("-o", "--output", type=Path, required=True, help="output mesh file")
    p.add_argument("--landmarks", type=Path, help="landmark file (right eye outer, left eye outer, nose tip)")
    p.add_argument("--landmarks-out", type=Path, help="write the carried-over landmarks here")
    p.add_argument("--target-vertices", type=int, help="remesh to this many vertices (within 5%%)")
    p.add_argument("--target-edge-length", type=float, help="remesh to this edge length")
    p.add_argument("--close-holes", type=int, default=30,
                   help="close holes of up to this many boundary edges (default 30; 0 keeps every hole)")
    p.add_argument("--crop-radius", type=float, help="keep the surface within this radius of the nose tip")
    p.add_argument("--crop-metric", choices=("geodesic", "euclidean"), default="geodesic")
    p.set_defaults(run=_run_preprocess)


def _run_preprocess(args):
    from ..io import read_landmarks, read_mesh, write_landmarks, write_mesh
    from ..preprocess import PreprocessConfig, preprocess

    start = time.perf_counter()
    mesh = read_mesh(args.mesh)
    if args.landmarks:
        mesh = mesh.with_landmarks(read_landmarks(args.landmarks, mesh=mesh))
    remesh = args.target_vertices is not None or args.target_edge_length is not None
    config = PreprocessConfig(
        close_holes=args.close_holes or None, remesh=remesh, target_vertices=args.target_vertices,
        target_edge_length=args.target_edge_length, crop_radius=args.crop_radius,
        crop_metric=args.crop_metric,
    )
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
    p.add_argument("mesh", type=Path, help="face mesh file (.obj .ply .off .stl .wrl), in millimetres")
    p.add_argument("-o", "--output", type=Path, required=True, help="output landmark file (.txt)")
    p.add_argument("--figure", type=Path, help="also draw the face and the points found (.png, .svg or .pdf)")
    p.add_argument("--min-confidence", type=float, help="refuse detections below this confidence (default 0.5)")
    p.set_defaults(run=_run_landmarks)


def _run_landmarks(args):
    from ..io import read_mesh, write_landmarks
    from ..landmarks import DetectConfig, with_detected_landmarks

    start = time.perf_counter()
    if args.figure is not None and args.figure.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ValueError(f"{args.figure}: --figure must end in .png, .svg or .pdf")
    config = DetectConfig() if args.min_confidence is None else DetectConfig(min_confidence=args.min_confidence)
    mesh, found = with_detected_landmarks(read_mesh(args.mesh), config)
    write_landmarks(args.output, found.points)
    if args.figure is not None:
        from ..viz import plot_mesh, save_figure

        shown = FaceMesh(mesh.V, mesh.F, found.points, mesh.name)
        save_figure(plot_mesh(shown, title=f"{args.mesh.name}: confidence {found.confidence:.2f}"), args.figure)
    print(f"{args.mesh}: {found.summary()}")
    print(f"wrote {args.output} in {time.perf_counter() - start:.2f} s")
    return 0


def _add_describe(sub):
    from ..descriptor import EXTRACTIONS, REPRESENTATIONS
    from ..geodesics import METHODS

    p = sub.add_parser(
        "describe",
        help="compute the 3PRL points of a face",
        description="Pre-process a face (unless --no-preprocess), compute its three-polar potential, "
                    "level curves and radial curves, and write their intersection points (3PRL) "
                    "to an .npz file with arrays points (K, M, 3) and mask (K, M), and the whole curves the "
                    "curve matchers compare: radial_curves (M, T, 3), radial_mask, level_curves (K, T, 3), "
                    "level_closed.",
    )
    p.add_argument("mesh", type=Path, help="face mesh file (.obj .ply .off .stl .wrl)")
    p.add_argument("--landmarks", type=landmarks_argument, required=True,
                   help="landmark file: three rows 'x y z' (optionally preceded by a name): "
                        "right eye outer corner, left eye outer corner, nose tip; or 'auto' to detect "
                        "them from the geometry (recorded in the .npz's metadata as detected)")
    p.add_argument("--raw", action="store_true",
                   help="the scan is raw: remove spikes and outliers, fill eye and brow holes, upsample a "
                        "coarse scan (PreprocessConfig.for_raw_scans)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output .npz")
    p.add_argument("--levels", type=int, default=20, help="K, number of level curves (default 20)")
    p.add_argument("--lines", type=int, default=36, help="M, number of radial curves (default 36)")
    p.add_argument("--geodesic", choices=METHODS, default="heat", help="geodesic method (default heat)")
    p.add_argument("--extract", choices=EXTRACTIONS, default="exact",
                   help="exact curves, or the paper's vertex bands (default exact)")
    p.add_argument("--alpha", type=alpha_option, default="boundary",
                   help="last level: 'boundary' (lowest potential on the border, default), "
                        "'max' (the paper's), or a span in mm above the minimum")
    p.add_argument("--representation", choices=REPRESENTATIONS, default="3prl",
                   help="3prl (default), or a baseline: level curves alone, radial curves alone")
    p.add_argument("--unipolar", action="store_true",
                   help="levels of the nose-tip potential only (the unipolar baseline)")
    p.add_argument("--axis", choices=("reference", "surface"), default="reference",
                   help="axis of the radial half-planes: normal of the reference-point triangle (default) "
                        "or the surface normal at C_e (better for --unipolar)")
    p.add_argument("--eps", type=float, help="level band half-width (default 2 x mean edge length)")
    p.add_argument("--eps-p", type=float, help="radial band half-width (default the mean edge length)")
    p.add_argument("--no-preprocess", action="store_true", help="use the mesh as it is")
    p.add_argument("--target-vertices", type=int, help="remesh to this many vertices first")
    p.add_argument("--figure", type=Path, help="also draw the face, curves and points (.png or .svg)")
    p.set_defaults(run=_run_describe)


def _run_describe(args):
    from ..descriptor import DescriptorConfig, describe_stages, descriptor_from_stages
    from ..pipeline import prepare_file, with_detection_record

    start = time.perf_counter()
    config = DescriptorConfig(
        levels=args.levels, lines=args.lines, geodesic=args.geodesic, extract=args.extract,
        alpha=args.alpha, representation=args.representation, eps=args.eps, eps_p=args.eps_p, axis=args.axis,
        reference=("nose_tip",) if args.unipolar else DescriptorConfig().reference,
    )
    if args.figure is not None and args.figure.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ValueError(f"{args.figure}: --figure must end in .png, .svg or .pdf")
    if args.no_preprocess and args.raw:
        raise ValueError("--raw cleans the scan in pre-processing: it cannot go with --no-preprocess")
    if args.no_preprocess:
        mesh, detected = prepare_file(args.mesh, args.landmarks, preprocess_config=False)
    else:
        mesh, detected = prepare_file(args.mesh, args.landmarks, raw=args.raw, target_vertices=args.target_vertices)
    if detected is not None:
        print(f"{args.mesh}: landmarks detected, {detected.summary()}")
    stages = describe_stages(mesh, config)
    descriptor = with_detection_record(descriptor_from_stages(stages), detected)
    if args.figure is not None:
        from ..viz import plot_description, save_figure

        fig = plot_description(stages, descriptor, title=f"{args.mesh.name}: K={config.levels}, M={config.lines}")
        save_figure(fig, args.figure)
    descriptor.save(args.output)
    print(f"{args.output}: {descriptor.n_found} points found, {descriptor.n_missing} missing "
          f"(K={config.levels} x M={config.lines}) in {time.perf_counter() - start:.2f} s")
    return 0


def _add_compare(sub):
    from ..distances import METRICS

    p = sub.add_parser(
        "compare",
        help="the distance between two described faces",
        description="Print the distance between two descriptors written by tprl describe, under a metric: "
                    "the paper's hausdorff, indexed, or a curve matcher (elastic_radial, elastic_levels, "
                    "indexed_weighted, fusion; fusion needs --weights from tprl fit-weights).",
    )
    p.add_argument("a", type=Path, help="a descriptor (.npz)")
    p.add_argument("b", type=Path, help="another descriptor (.npz)")
    p.add_argument("--metric", default="hausdorff", choices=tuple(METRICS), help="default hausdorff")
    p.add_argument("--weights", help="curve matchers: weights fitted by tprl fit-weights (W.npz), or 'upper'")
    p.set_defaults(run=_run_compare)


def _run_compare(args):
    from ..distances import compare

    for path in (args.a, args.b):
        if not path.is_file():
            raise TprlError(f"{path}: no such descriptor file")
    print(f"{compare(args.a, args.b, args.metric, weights=args.weights):.6g}")
    return 0
