"""Which stage of ``make study`` depends on the machine, and by how much (prints a table per stage).

Runs the study of a config (default: ``make study``'s) once per setting, each
in its own process with a fresh cache, and compares every stage with the first
setting's run: the generated faces, the pre-processed meshes, the geodesic
potentials, the descriptors (the four representations), the distance
matrices and the retrieval measures; then prints the range of each figure over
the runs.  A setting emulates another machine on this one: thread counts
(``OMP_NUM_THREADS``, OpenBLAS's, open3d's), the SIMD kernels numpy dispatches
to (``NPY_DISABLE_CPU_FEATURES``), OpenBLAS's kernels (``OPENBLAS_CORETYPE``),
or a libm that rounds the built-in faces' template or vertices otherwise
(``triangulation-ulp-<k>``, ``vertices-ulp-<k>``).

    python experiments/reproducibility.py [--config experiments/configs/study_synthetic.toml]
        [--settings reference,open3d-1,numpy-avx2,...] [--same-faces] [--out /tmp/tprl-repro] [--reuse]

Each run takes as long as a cold ``make study`` (about 50 s on 2 cores).  The
stage outputs are read back from each run's cache, paired by scan (a cache key
is made from a stage's inputs, so two runs whose faces differ have no key in
common).  ``--same-faces`` runs every setting on the faces the first run
generated, to see the later stages' own sensitivity.  ``--out`` keeps every
run (``<out>/<setting>/``: ``cache/``, ``paper/`` as ``tprl study`` writes it
without its figures, ``generated.npz``, ``runtime.json``); ``--reuse``
compares the runs already there and runs only the missing ones.
"""

from __future__ import annotations

import argparse
import ctypes
import glob
import json
import os
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

#: numpy's dispatch targets on x86-64 (numpy >= 2.4 groups): disabling X86_V4 and the AVX-512
#: extensions leaves AVX2 (an AVX2 machine), disabling X86_V3 too leaves the SSE4.2 baseline.
NUMPY_NO_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"
NUMPY_NO_AVX2 = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"


@dataclass(frozen=True)
class Setting:
    """One emulated machine: environment variables, open3d's thread count, and a libm's rounding."""

    env: dict = field(default_factory=dict)
    open3d_threads: int | None = None
    #: Round the other way, by one ulp, the built-in faces' template points as their triangulation
    #: sees them ("triangulation", :func:`_nudge_triangulation`) or one in ten of their vertex
    #: coordinates ("vertices"): what another libm or SIMD kernel does.  None: nothing.
    nudge: str | None = None
    seed: int = 0


SETTINGS = {
    "reference": Setting(),
    "omp-1": Setting({"OMP_NUM_THREADS": "1"}),
    "omp-4": Setting({"OMP_NUM_THREADS": "4"}),
    "open3d-1": Setting(open3d_threads=1),
    "open3d-4": Setting(open3d_threads=4),
    "openblas-1": Setting({"OPENBLAS_NUM_THREADS": "1"}),
    "openblas-haswell": Setting({"OPENBLAS_CORETYPE": "Haswell"}),
    "openblas-sandybridge": Setting({"OPENBLAS_CORETYPE": "SandyBridge"}),
    "numpy-avx2": Setting({"NPY_DISABLE_CPU_FEATURES": NUMPY_NO_AVX512}),
    "numpy-sse": Setting({"NPY_DISABLE_CPU_FEATURES": NUMPY_NO_AVX2}),
    # what an AVX2 machine (no AVX-512) picks: numpy's AVX2 kernels, OpenBLAS's Haswell ones
    "avx2-machine": Setting({"NPY_DISABLE_CPU_FEATURES": NUMPY_NO_AVX512, "OPENBLAS_CORETYPE": "Haswell"}),
    **{f"triangulation-ulp-{k}": Setting(nudge="triangulation", seed=k) for k in range(1, 7)},
    **{f"vertices-ulp-{k}": Setting(nudge="vertices", seed=k) for k in range(1, 4)},
}
#: The variables a setting may set: a worker gets none of them from the caller's environment.
_ENV_NAMES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_CORETYPE",
              "NPY_DISABLE_CPU_FEATURES")
DEFAULT_SETTINGS = ("reference,omp-1,omp-4,open3d-1,open3d-4,openblas-1,openblas-haswell,numpy-avx2,numpy-sse,"
                    "avx2-machine")


# ------------------------------------------------------------------ worker (one setting, its own process)

def _openblas_cores() -> dict:
    """The kernel family each bundled OpenBLAS picked (numpy's and scipy's), e.g. ``SkylakeX``."""
    import scipy

    found = {}
    for package, pattern, symbol in ((np, "libscipy_openblas64_*.so", "scipy_openblas_get_corename64_"),
                                     (scipy, "libscipy_openblas-*.so", "scipy_openblas_get_corename")):
        libs = glob.glob(str(Path(package.__file__).parent.parent / f"{package.__name__}.libs" / pattern))
        try:
            function = getattr(ctypes.CDLL(libs[0]), symbol)
        except (IndexError, OSError, AttributeError):
            continue
        function.restype = ctypes.c_char_p
        found[package.__name__] = function().decode()
    return found


def _runtime(open3d_threads) -> dict:
    """What this process runs on: numpy's SIMD kernels, OpenBLAS's, open3d's threads (set here), the settings."""
    import open3d as o3d

    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    if open3d_threads is not None:
        o3d.utility.set_max_threads(int(open3d_threads))
    return {"numpy": np.__version__, "numpy_dispatch": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
            "openblas_core": _openblas_cores(), "open3d_threads": o3d.utility.get_max_threads(),
            "env": {k: v for k, v in os.environ.items() if k in _ENV_NAMES}}


def _save_faces(data, path: Path) -> None:
    """The generated faces of ``data`` (vertices, triangles, name, landmarks), by scan key."""
    arrays = {}
    for i, info in enumerate(data.infos):
        mesh = data[i].mesh
        names = list(mesh.landmarks)
        arrays |= {f"{info.key}/V": mesh.V, f"{info.key}/F": mesh.F, f"{info.key}/name": np.array(mesh.name),
                   f"{info.key}/landmark_names": np.array(names, dtype=str),
                   f"{info.key}/landmark_points": np.array([mesh.landmarks[n] for n in names])}
    np.savez(path, **arrays)


def _dataset_of_faces(data, run: Path):
    """``data``'s scans with the faces another run generated (to test the later stages on the same input)."""
    from tprl.data.scan import FaceDataset, FaceScan
    from tprl.mesh import FaceMesh

    faces = _generated(run)

    def load(info):
        f = faces[info.key]
        landmarks = dict(zip((str(n) for n in f["landmark_names"]), f["landmark_points"]))
        return FaceScan(info, FaceMesh(f["V"], f["F"], landmarks=landmarks, name=str(f["name"])))

    return FaceDataset(data.infos, load, name=f"{data.name}, faces of {run.name}")


def _nudged(X, rng, fraction):
    """``X`` with ``fraction`` of its values moved by one ulp, up or down."""
    direction = rng.choice([-np.inf, 0.0, np.inf], size=X.shape, p=[fraction / 2, 1 - fraction, fraction / 2])
    return np.where(direction == 0.0, X, np.nextafter(X, direction))


def _nudge_triangulation(seed: int) -> None:
    """From now on (this process), the built-in template is triangulated from points nudged by an ulp.

    The emulation of another libm or SIMD kernel.  The template's lattice
    points are sums and products, the same to the bit anywhere; its outline
    and landmark points come from ``power``, ``cos``, ``sin`` and a
    least-squares fit, which other kernels round the other way in about two
    thirds of them (``NPY_DISABLE_CPU_FEATURES`` shows it here).  Half the
    coordinates of those points (told apart from the lattice's rows, which
    share their height) are nudged, for the triangulation only: scipy's
    Delaunay, whose ties between co-circular points the last bit decides.
    It replaces the name ``Delaunay`` in :mod:`tprl.data.synthetic`: there is
    no public hook, and this is an experiment's emulation, not a use of the library.
    """
    from tprl.data import synthetic

    exact = synthetic.Delaunay
    rng = np.random.default_rng(seed)

    def nudged(points):
        points = np.array(points, dtype=np.float64)
        _, row, count = np.unique(points[:, 1], return_inverse=True, return_counts=True)
        computed = count[row] < 5
        points[computed] = _nudged(points[computed], rng, 0.5)
        return exact(points)

    synthetic.Delaunay = nudged
    synthetic._build_template.cache_clear()


def _nudge_vertices(data, seed: int):
    """``data``'s scans with one in ten vertex coordinates moved by one ulp (the triangles as they are)."""
    import dataclasses

    from tprl.data.scan import FaceDataset, FaceScan

    index = {info.key: i for i, info in enumerate(data.infos)}

    def load(info):
        scan = data[index[info.key]]
        V = _nudged(scan.mesh.V, np.random.default_rng([seed, index[info.key]]), 0.1)
        return FaceScan(info, dataclasses.replace(scan.mesh, V=V), scan.annotation)

    return FaceDataset(data.infos, load, name=f"{data.name}, vertices nudged (seed {seed})")


def _worker(config_path: Path, out: Path, setting: Setting, faces_from: Path | None) -> None:
    from tprl.study import StudyConfig, flat_study_options, load_source, run_study, write_study

    out.mkdir(parents=True, exist_ok=True)
    runtime = _runtime(setting.open3d_threads)
    runtime["nudge"] = None if setting.nudge is None else f"{setting.nudge}, seed {setting.seed}"
    if setting.nudge == "triangulation":
        _nudge_triangulation(setting.seed)
    table = tomllib.loads(config_path.read_text()).get("study", {})
    config = StudyConfig.from_options(**flat_study_options(table), cache=True, cache_dir=str(out / "cache"))
    data = load_source(config)
    given = faces_from is not None or setting.nudge == "vertices"
    if faces_from is not None:
        data = _dataset_of_faces(data, faces_from)
    if setting.nudge == "vertices":
        data = _nudge_vertices(data, setting.seed)
    _save_faces(data, out / "generated.npz")
    start = time.perf_counter()
    result = run_study(config, dataset=data if given else None)
    runtime["seconds"] = time.perf_counter() - start
    runtime["faces_from"] = None if faces_from is None else str(faces_from)
    write_study(result, out / "paper", figures=False)
    (out / "runtime.json").write_text(json.dumps(runtime, indent=2))


# ------------------------------------------------------------------ comparison (in the parent)


def _read_entry(path: Path):
    """The payload arrays of a cache entry, and its metadata."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if not k.startswith("__")}, json.loads(str(z["__meta__"]))


def _stage_outputs(folder: Path) -> dict:
    """stage -> label -> payload arrays of a run's cache, labelled by scan (not by cache key).

    A cache key is made from the stage's inputs, so two runs whose faces
    differ by an ulp have no key in common; the labels pair them anyway: the
    scan for a pre-processed mesh, the scan and representation for a
    descriptor, the scan and reference points for potentials (their key is
    rebuilt from the pre-processing key with :func:`tprl.cache.potentials_key`).
    """
    from tprl.cache import potentials_key

    cache = folder / "cache"
    meshes = {path.stem: _read_entry(path) for path in sorted((cache / "preprocess").glob("*/*.npz"))}
    scans = {k: meta["name"] for k, (_, meta) in meshes.items()}
    outputs = {"preprocess": {scans[k]: arrays for k, (arrays, _) in meshes.items()}, "potentials": {},
               "descriptor": {}}
    configs = {}
    for path in sorted((cache / "descriptor").glob("*/*.npz")):
        arrays, meta = _read_entry(path)
        c = meta["config"]
        tag = f"{c['representation']}/{'+'.join(c['reference'])}"
        outputs["descriptor"][(meta["meta"]["mesh"], tag)] = arrays
        configs[(c["geodesic"], c["heat_time_factor"], tuple(c["reference"]))] = "+".join(c["reference"])
    for pre, scan in scans.items():
        for (geodesic, factor, reference), tag in configs.items():
            path = cache / "potentials" / (k := potentials_key(pre, geodesic, factor, reference))[:2] / f"{k}.npz"
            if path.is_file():
                outputs["potentials"][(scan, tag)] = _read_entry(path)[0]
    return outputs


def _array_difference(a, b):
    """Max |a - b| of two arrays of one shape (NaN where both are NaN counts as equal)."""
    if a.dtype.kind not in "fiub":
        return 0.0 if np.array_equal(a, b) else np.inf
    a, b = a.astype(np.float64), b.astype(np.float64)
    d = np.where(np.isnan(a) & np.isnan(b), 0.0, np.abs(a - b))
    return float(np.nan_to_num(d, nan=np.inf).max()) if d.size else 0.0


def _compare_payloads(ref: dict, other: dict) -> list:
    """One phrase per array name: how many items differ, by how much at most, how many changed shape."""
    counts = {}
    for label in sorted(set(ref) & set(other)):
        for name in (n for n in ref[label] if n in other[label]):
            a, b = ref[label][name], other[label][name]
            n_diff, n_shape, n, worst = counts.get(name, (0, 0, 0, 0.0))
            if a.shape != b.shape:
                n_diff, n_shape = n_diff + 1, n_shape + 1
            elif (d := _array_difference(a, b)) != 0:
                n_diff, worst = n_diff + 1, max(worst, d)
            counts[name] = (n_diff, n_shape, n + 1, worst)
    phrases = []
    for name, (n_diff, n_shape, n, worst) in counts.items():
        phrase = f"{name} {n_diff}/{n} differ"
        if n_diff > n_shape:
            phrase += f" (max {worst:.2g})"
        if n_shape:
            phrase += f" ({n_shape} in shape)"
        phrases.append(phrase)
    return phrases


def _generated(folder: Path) -> dict:
    """scan key -> {"V", "F", "name", "landmark_names", "landmark_points"} of the generated faces."""
    found = {}
    with np.load(folder / "generated.npz", allow_pickle=False) as z:
        for name in z.files:
            scan, array = name.rsplit("/", 1)
            found.setdefault(scan, {})[array] = z[name]
    return found


def _report(folder: Path) -> dict:
    return json.loads((folder / "paper" / "report.json").read_text())


def _matrices(folder: Path) -> dict:
    found = {}
    for path in sorted((folder / "paper").glob("distances_*.npz")):
        with np.load(path, allow_pickle=False) as z:
            found[path.stem.removeprefix("distances_")] = z["values"]
    return found


def _measure_line(m: dict) -> str:
    return f"{m['retrieval_errors']:>2d}/{m['retrieval_queries']} {m['rank1']:.3f} {m['map']:.3f} {m['eer']:.3f}"


def compare(ref_dir: Path, other_dir: Path) -> list:
    """Lines describing how ``other_dir``'s run differs from ``ref_dir``'s, stage by stage."""
    ref_out, other_out = _stage_outputs(ref_dir), _stage_outputs(other_dir)
    lines = []
    for stage, ref, other in [("generated", _generated(ref_dir), _generated(other_dir)),
                              *((stage, ref_out[stage], other_out[stage]) for stage in ref_out)]:
        parts = [p for p in _compare_payloads(ref, other)
                 if not p.startswith(("landmark_names ", "names ", "name "))]
        if set(ref) != set(other):
            parts.append(f"{len(set(ref) ^ set(other))} items in only one run")
        lines.append(f"  {stage:<11} " + "; ".join(parts))
    ref_m, other_m = _matrices(ref_dir), _matrices(other_dir)
    ref_r, other_r = _report(ref_dir), _report(other_dir)
    for name, D in ref_m.items():
        E = other_m[name]
        d = np.abs(D - E)
        changed = int(np.count_nonzero(np.triu(d, 1)))
        relative = float((d / np.where(D > 0, D, 1.0)).max())
        a, b = ref_r["metrics"][name], other_r["metrics"][name]
        retrieved = sum(q["retrieved"] != r["retrieved"]
                        for q, r in zip(ref_r["retrieval"][name], other_r["retrieval"][name]))
        moved = "" if _measure_line(a) == _measure_line(b) else f"; measures {_measure_line(a)} -> {_measure_line(b)}"
        lines.append(f"  {name:<20} {changed:>3d}/{D.shape[0] * (D.shape[0] - 1) // 2} pairs differ, "
                     f"max {d.max():.3g} mm (relative {relative:.2g}); {retrieved} retrieval lists differ{moved}")
    return lines


def bounds(measures: list) -> list:
    """One line per metric: the range of each figure over the runs' measures."""
    lines = [f"  {'metric':<20} {'wrong':>7} {'rank-1':>13} {'mAP':>13} {'EER':>13}"]
    for name in measures[0]:
        values = {f: [m[name][f] for m in measures] for f in ("retrieval_errors", "rank1", "map", "eer")}
        wrong = values.pop("retrieval_errors")
        lines.append(f"  {name:<20} {min(wrong):>3d}-{max(wrong):<3d} " +
                     " ".join(f"{min(v):.3f}-{max(v):.3f}".rjust(13) for v in values.values()))
    return lines


def _run(name: str, config: Path, folder: Path, faces_from: Path | None) -> None:
    """One worker process: the study of ``config`` under setting ``name``, into ``folder``."""
    env = {k: v for k, v in os.environ.items() if k not in _ENV_NAMES} | SETTINGS[name].env
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    command = [sys.executable, __file__, "--worker", name, "--config", str(config), "--out", str(folder)]
    if faces_from is not None:
        command += ["--faces-from", str(faces_from)]
    subprocess.run(command, env=env, check=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=REPO / "experiments" / "configs" / "study_synthetic.toml")
    parser.add_argument("--settings", default=DEFAULT_SETTINGS,
                        help=f"comma-separated, the first is the reference; known: {', '.join(SETTINGS)}")
    parser.add_argument("--out", type=Path, default=Path("/tmp") / "tprl-repro")
    parser.add_argument("--same-faces", action="store_true",
                        help="run every setting on the faces the first one generated: each later stage's own "
                             "sensitivity (the folders are named <setting>+same-faces)")
    parser.add_argument("--reuse", action="store_true", help="use the runs already in --out, run only the missing ones")
    parser.add_argument("--worker", choices=SETTINGS, help=argparse.SUPPRESS)
    parser.add_argument("--faces-from", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        _worker(args.config, args.out, SETTINGS[args.worker], args.faces_from)
        return 0
    names = args.settings.split(",")
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        parser.error(f"unknown setting(s) {', '.join(unknown)}; known: {', '.join(SETTINGS)}")
    folders = [args.out / names[0]]
    folders += [args.out / (f"{n}+same-faces" if args.same_faces else n) for n in names[1:]]
    for name, folder in zip(names, folders):
        if folder.exists():
            if args.reuse:
                continue
            parser.error(f"{folder} exists: give another --out, or --reuse to compare the runs there")
        print(f"running {folder.name} ...", flush=True)
        _run(name, args.config, folder, folders[0] if args.same_faces and folder != folders[0] else None)
    ref = folders[0]
    for name, folder in zip(names, folders):
        runtime = json.loads((folder / "runtime.json").read_text())
        print(f"\n{folder.name}: numpy {runtime['numpy']} dispatching to {runtime['numpy_dispatch']}, OpenBLAS "
              f"{runtime['openblas_core']}, open3d on {runtime['open3d_threads']} threads, env {runtime['env']}, "
              f"nudged: {runtime.get('nudge')}, study {runtime['seconds']:.0f} s")
        if folder == ref:
            print("\n".join(f"  {metric:<20} {_measure_line(m)}" for metric, m in _report(ref)["metrics"].items()))
        else:
            print("\n".join(compare(ref, folder)))
    print(f"\nthe figures over the {len(folders)} runs (lowest-highest; the distinct results: "
          f"{len({json.dumps(_report(f)['metrics'], sort_keys=True) for f in folders})})")
    print("\n".join(bounds([_report(f)["metrics"] for f in folders])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
