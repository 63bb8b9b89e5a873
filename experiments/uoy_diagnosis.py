"""Where recognition is lost on real scans as they come, stage by stage (University of York scans).

Each person has two captures, ``08`` and ``10`` (two expressions).  Every scan
is taken as it comes (no crop by hand, reference points detected), and each
stage is measured on its own:

(a) detection: accepted or refused (the reason's first words), the unit found,
    and the captures that hold no face at all (the largest connected piece of
    surface under ``--no-face-area`` mm^2);
(b) detector consistency: capture 10's detected points brought into capture
    08's frame by a rigid ICP of the face regions (``--region`` mm about the
    detected nose tip, started from the points' Kabsch fit), then the distance
    between the two captures' points, per point;
(c) 3PRL points: both captures pre-processed as raw scans and described with
    ``alpha`` = 100, 70 and 50 mm; after a Kabsch fit of the points found in
    both, the mean distance between corresponding points for the same person
    (08 vs 10) against as many pairs of different people (08 vs 08, 10 vs 10
    of neighbours in the list), per level too, the fraction of points found in
    both, and rank-1 (08 as gallery, 10 as probes; a refused scan is a miss);
(d) the border: the lowest ``U3`` on the outer border above the minimum of
    ``U3``: how often a last level of 100 / 70 / 50 mm is cut by it;
(e) the crop: (c) and (d) with ``crop_radius`` None / 110 / 150 mm;
(f) the cleaning: vertices and area after each pre-processing step (the
    default raw-scan preset, crop included).

Run from the repository root (one process; about 8 s a scan)::

    python experiments/uoy_diagnosis.py [--uoy-dir /work/data/uoy] [--people N] [--out results/uoy_diagnosis]

``--uoy-dir`` defaults to ``$TPRL_UOY_DIR``.  It prints the tables and writes
``diagnosis.json`` and ``config.json`` to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from tprl import __version__
from tprl.descriptor import DescriptorConfig, describe, landmark_solver
from tprl.distances import icp_align, kabsch
from tprl.errors import TprlError
from tprl.io import read_mesh
from tprl.landmarks import with_detected_landmarks
from tprl.levels import three_polar_potential
from tprl.mesh import REFERENCE_LANDMARKS, boundary_edges, connected_components
from tprl.preprocess import PreprocessConfig, preprocess

ALPHAS = (100.0, 70.0, 50.0)
CROPS = (None, 110.0, 150.0)
CAPTURES = ("08", "10")
SHORT = {"right_eye_outer": "r1", "left_eye_outer": "r2", "nose_tip": "r3"}
NAME = re.compile(r"^(\d{5})-(08|10)-.+\.obj$")


@dataclass(frozen=True)
class Settings:
    """The options of a run (written to config.json)."""

    alphas: tuple = ALPHAS
    crops: tuple = CROPS
    default_crop: float | None = 110.0      #: the crop of stage (f) and of the ICP-free tables
    no_face_area: float = 7000.0            #: mm^2: a largest piece smaller than this is a failed capture
    region: float = 80.0                    #: mm about the detected nose tip aligned in (b)
    icp_distances: tuple = (20.0, 5.0)      #: max_distance of the ICP rounds of (b), mm
    first_person: int = 24
    last_person: int = 119


# -- the scans ---------------------------------------------------------------------------


def people(folder: Path, settings: Settings, limit: int | None = None) -> list:
    """``[(person, {"08": path, "10": path}), ...]``: the people with both captures, in order."""
    found = {}
    for path in sorted(Path(folder).glob("*.obj")):
        match = NAME.match(path.name)
        if match and settings.first_person <= int(match.group(1)) <= settings.last_person:
            found.setdefault(match.group(1), {})[match.group(2)] = path
    out = [(p, c) for p, c in sorted(found.items()) if set(c) == set(CAPTURES)]
    return out[:limit]


# -- (a) detection -----------------------------------------------------------------------


@dataclass(frozen=True)
class Detection:
    stem: str
    accepted: bool
    category: str               #: "accepted", or the refusal's first words (numbers as N)
    message: str
    unit: str                   #: the unit the detector found ("" if refused)
    confidence: float
    largest_piece_area: float   #: mm^2, of the raw scan
    no_face: bool               #: the largest piece is under Settings.no_face_area (a failed capture)
    points: dict                #: reference point name -> [x, y, z] (empty if refused)
    seconds: float


def _category(message: str, name: str) -> str:
    text = message[len(name) + 2:] if message.startswith(f"{name}: ") else message
    words = re.sub(r"[-+]?\d[\d.,e+-]*", "N", text).replace("(", " ").split()
    head = " ".join(words[:4]) if not text.startswith("no face found:") else " ".join(words[:7])
    return head.rstrip(":,;")


def largest_piece_area(V, F) -> float:
    """The area (mm^2) of the largest connected piece of surface."""
    _, labels = connected_components(F, len(V))
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    return float(np.bincount(labels[F[:, 0]], weights=area).max())


def detect_scan(mesh, settings: Settings):
    """(a): ``(Detection, mesh with its detected reference points or None)``."""
    start = time.perf_counter()
    largest = largest_piece_area(mesh.V, mesh.F)
    try:
        marked, found = with_detected_landmarks(mesh)
    except TprlError as error:
        return Detection(Path(mesh.name).stem, False, _category(str(error), mesh.name), str(error), "",
                         0.0, largest, largest < settings.no_face_area, {}, time.perf_counter() - start), None
    points = {n: [float(v) for v in found.points[n]] for n in REFERENCE_LANDMARKS}
    return Detection(Path(mesh.name).stem, True, "accepted", "", found.unit, float(found.confidence), largest,
                     largest < settings.no_face_area, points, time.perf_counter() - start), marked


# -- (d) the border and (f) the cleaning ------------------------------------------------------


@dataclass(frozen=True)
class Border:
    stem: str
    crop: float | None
    outer_excess: float     #: lowest U3 on the outer border (longest loop) above the minimum of U3, mm
    any_excess: float       #: lowest U3 on any border (holes too) above the minimum, mm
    n_loops: int


def outer_border(V, F) -> np.ndarray:
    """The vertices of the longest boundary loop (the connected pieces of the boundary-edge graph)."""
    E = boundary_edges(F)
    if len(E) == 0:
        return np.zeros(0, dtype=np.int64)
    graph = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V), len(V)))
    _, loop = csgraph.connected_components(graph, directed=False)
    length = np.bincount(loop[E[:, 0]], weights=np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1))
    return np.unique(E[loop[E[:, 0]] == int(np.argmax(length))])


def border(mesh, U3, crop) -> Border:
    """(d) of one pre-processed mesh and its ``U3``."""
    minimum = float(U3.min())
    outer = outer_border(mesh.V, mesh.F)
    every = np.unique(boundary_edges(mesh.F))
    E = boundary_edges(mesh.F)
    n_loops = 0
    if len(E):
        graph = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(mesh.n_vertices,) * 2)
        n_loops = len(np.unique(csgraph.connected_components(graph, directed=False)[1][E[:, 0]]))
    return Border(Path(mesh.name).stem, crop, float(U3[outer].min() - minimum) if len(outer) else float("inf"),
                  float(U3[every].min() - minimum) if len(every) else float("inf"), n_loops)


@dataclass(frozen=True)
class Cleaning:
    stem: str
    steps: tuple        #: (name, vertices after, area after in mm^2), the raw scan first


def _area(V, F) -> float:
    return float(0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum())


def _through(config: PreprocessConfig, step: str) -> PreprocessConfig:
    """``config`` with only the steps up to ``step`` on (the order of :func:`tprl.preprocess.preprocess`)."""
    order = ("clean", "repair_non_manifold", "remove_outliers", "remove_spikes", "keep_component", "close_holes",
             "close_holes_near", "crop")
    on = set(order[: order.index(step) + 1])
    return dataclasses.replace(
        config, clean="clean" in on, repair_non_manifold="repair_non_manifold" in on,
        remove_outliers=config.remove_outliers if "remove_outliers" in on else None,
        remove_spikes=config.remove_spikes if "remove_spikes" in on else None,
        keep_component=config.keep_component if "keep_component" in on else "all",
        close_holes=config.close_holes if "close_holes" in on else None,
        close_holes_diameter=config.close_holes_diameter if "close_holes" in on else None,
        close_holes_near=config.close_holes_near if "close_holes_near" in on else None,
        crop_radius=config.crop_radius if "crop" in on else None,
        remesh=False, upsample=False, target_vertices=None, target_edge_length=None)


def cleaning(mesh, config: PreprocessConfig, final) -> Cleaning:
    """(f): vertices and area after each step, each prefix of the pre-processing run on its own."""
    steps = [("raw", mesh.n_vertices, _area(mesh.V, mesh.F))]
    for step in ("clean", "repair_non_manifold", "remove_outliers", "remove_spikes", "keep_component",
                 "close_holes", "close_holes_near", "crop"):
        if step == "crop" and config.crop_radius is None:
            continue
        m = preprocess(mesh, _through(config, step)).mesh
        steps.append((step, m.n_vertices, _area(m.V, m.F)))
    steps.append(("upsample+remesh", final.n_vertices, _area(final.V, final.F)))
    return Cleaning(Path(mesh.name).stem, tuple(steps))


# -- one scan through every crop ---------------------------------------------------------


@dataclass
class Scan:
    """What the later stages need of one scan (kept in memory, not written)."""

    detection: Detection
    descriptors: dict = field(default_factory=dict)     #: (crop, alpha) -> Descriptor
    failures: dict = field(default_factory=dict)        #: crop -> error message (pre-processing or description)
    borders: list = field(default_factory=list)
    cleaning: Cleaning | None = None
    region: np.ndarray | None = None                    #: cleaned (uncropped) vertices near the nose tip


def process_scan(path: Path, settings: Settings) -> Scan:
    raw = read_mesh(path)
    detection, marked = detect_scan(raw, settings)
    scan = Scan(detection)
    if marked is None:
        return scan
    for crop in settings.crops:
        config = PreprocessConfig.for_raw_scans(crop_radius=crop)
        try:
            mesh = preprocess(marked, config).mesh
            solver = landmark_solver(mesh)
            U3 = three_polar_potential(solver.distances(mesh.landmark_points(), on_unreachable="inf"))
            scan.borders.append(border(mesh, U3, crop))
            for alpha in settings.alphas:
                scan.descriptors[crop, alpha] = describe(mesh, DescriptorConfig(alpha=alpha), solver=solver)
        except TprlError as error:
            scan.failures[crop] = str(error)
            continue
        if crop is None:
            nose = mesh.landmarks["nose_tip"]
            scan.region = mesh.V[np.linalg.norm(mesh.V - nose, axis=1) <= settings.region].copy()
        if crop == settings.default_crop:
            scan.cleaning = cleaning(marked, config, mesh)
    return scan


# -- (b) detector consistency ------------------------------------------------------------


@dataclass(frozen=True)
class Consistency:
    people: int
    median: dict        #: point -> median distance between the captures' points after alignment, mm
    p90: dict
    icp_rmse_median: float
    per_person: dict    #: person -> point -> mm


def align_captures(P10, P08, region10, region08, distances=(20.0, 5.0)):
    """The rigid motion ``x -> R x + t`` of capture 10 onto 08: Kabsch of the points, then ICP of the regions."""
    R, t = kabsch(P10, P08)
    for d in distances:
        R1, t1 = icp_align(region10 @ R.T + t, region08, max_distance=d)
        R, t = R1 @ R, R1 @ t + t1
    return R, t


def consistency(scans: dict, settings: Settings) -> Consistency:
    rows, rmse = {}, []
    for person, pair in scans.items():
        a, b = pair["08"], pair["10"]
        if a.region is None or b.region is None:
            continue
        P08 = np.array([a.detection.points[n] for n in REFERENCE_LANDMARKS])
        P10 = np.array([b.detection.points[n] for n in REFERENCE_LANDMARKS])
        R, t = align_captures(P10, P08, b.region, a.region, settings.icp_distances)
        moved = b.region @ R.T + t
        d = cKDTree(a.region).query(moved)[0]
        rmse.append(float(np.sqrt(np.mean(d[d < settings.icp_distances[-1]] ** 2))))
        rows[person] = {SHORT[n]: float(e) for n, e in zip(REFERENCE_LANDMARKS,
                                                            np.linalg.norm(P10 @ R.T + t - P08, axis=1))}
    med = {k: float(np.median([r[k] for r in rows.values()])) if rows else float("nan") for k in SHORT.values()}
    p90 = {k: float(np.percentile([r[k] for r in rows.values()], 90)) if rows else float("nan") for k in SHORT.values()}
    return Consistency(len(rows), med, p90, float(np.median(rmse)) if rmse else float("nan"), rows)


# -- (c) 3PRL points ---------------------------------------------------------------------


@dataclass(frozen=True)
class PairDistance:
    mean: float             #: mean distance of the points found in both after their Kabsch fit, mm
    found_both: float       #: fraction of the K x M points found in both
    per_level: np.ndarray   #: (K,) mean distance per level (NaN where none in both)


def point_distance(a, b) -> PairDistance:
    """Distances between corresponding 3PRL points of two descriptors after a Kabsch fit of ``b`` onto ``a``."""
    both = a.mask & b.mask
    K = a.mask.shape[0]
    if both.sum() < 3:
        return PairDistance(float("inf"), float(both.mean()), np.full(K, np.nan))
    R, t = kabsch(b.points[both], a.points[both])
    d = np.full(a.mask.shape, np.nan)
    d[both] = np.linalg.norm(b.points[both] @ R.T + t - a.points[both], axis=1)
    with np.errstate(invalid="ignore"):
        per_level = np.nanmean(np.where(both, d, np.nan), axis=1) if both.any() else np.full(K, np.nan)
    return PairDistance(float(d[both].mean()), float(both.mean()), per_level)


@dataclass(frozen=True)
class Separation:
    crop: float | None
    alpha: float
    described: int              #: people with both captures described
    genuine_median: float
    impostor_median: float
    impostors_below_genuine_median: float   #: fraction of impostor pairs closer than the median genuine pair
    genuine_found_both: float
    impostor_found_both: float
    genuine_per_level: list
    impostor_per_level: list
    rank1_described: float      #: rank-1 among the described people (probe 10, gallery 08)
    rank1_all: float            #: the same over every person (a refused or failed scan is a miss)


def impostor_pairs(persons: list) -> list:
    """As many impostor pairs as people: person i against person i+1 (cyclic), 08 vs 08 for even i, 10 vs 10 odd."""
    n = len(persons)
    if n < 2:
        return []
    return [(persons[i], persons[(i + 1) % n], CAPTURES[i % 2]) for i in range(n)]


def separation(scans: dict, crop, alpha, n_people: int) -> Separation:
    key = (crop, alpha)
    persons = [p for p, pair in scans.items() if all(key in pair[c].descriptors for c in CAPTURES)]
    genuine = [point_distance(scans[p]["08"].descriptors[key], scans[p]["10"].descriptors[key]) for p in persons]
    impostor = [point_distance(scans[p][c].descriptors[key], scans[q][c].descriptors[key])
                for p, q, c in impostor_pairs(persons)]
    g = np.array([x.mean for x in genuine])
    i = np.array([x.mean for x in impostor])
    correct = 0
    for p in persons:
        probe = scans[p]["10"].descriptors[key]
        d = [point_distance(scans[q]["08"].descriptors[key], probe).mean for q in persons]
        correct += persons[int(np.argmin(d))] == p
    with np.errstate(invalid="ignore"):
        g_level = np.nanmean([x.per_level for x in genuine], axis=0) if genuine else []
        i_level = np.nanmean([x.per_level for x in impostor], axis=0) if impostor else []
    med = (lambda x: float(np.median(x)) if len(x) else float("nan"))
    return Separation(crop, alpha, len(persons), med(g), med(i),
                      float(np.mean(i < np.median(g))) if len(i) else float("nan"),
                      float(np.mean([x.found_both for x in genuine])) if genuine else float("nan"),
                      float(np.mean([x.found_both for x in impostor])) if impostor else float("nan"),
                      [float(v) for v in g_level], [float(v) for v in i_level],
                      correct / len(persons) if persons else float("nan"), correct / max(n_people, 1))


# -- the run -----------------------------------------------------------------------------


def _crop_name(crop) -> str:
    return "none" if crop is None else f"{crop:g}"


def report(scans: dict, settings: Settings, seconds: float, note: str) -> dict:
    everything = [s for pair in scans.values() for s in pair.values()]
    detections = [s.detection for s in everything]
    out = {"version": __version__, "note": note, "seconds": seconds, "people": len(scans), "scans": len(everything)}

    print(f"\n{note}\n{len(scans)} people, {len(everything)} scans, {seconds / 60:.1f} min\n")
    print("(a) detection")
    categories = Counter(d.category for d in detections)
    for category, n in categories.most_common():
        no_face = sum(d.no_face for d in detections if d.category == category)
        print(f"  {n:4d}  {category}" + (f"  ({no_face} of them failed captures: no piece >= "
                                          f"{settings.no_face_area:g} mm^2)" if no_face else ""))
    units = Counter(d.unit for d in detections if d.accepted)
    no_face = sum(d.no_face for d in detections)
    both = sum(all(pair[c].detection.accepted for c in CAPTURES) for pair in scans.values())
    print(f"  units found: {dict(units)}; captures holding no face (largest piece < {settings.no_face_area:g} mm^2): "
          f"{no_face}; people with both captures accepted: {both} of {len(scans)}")
    out["detection"] = {"categories": dict(categories), "units": dict(units), "no_face": no_face,
                        "both_accepted": both, "rows": [dataclasses.asdict(d) for d in detections]}
    failures = Counter((_crop_name(c), _category(m, m.split(": ")[0])) for s in everything for c, m in s.failures.items())
    if failures:
        print("  refused after detection (pre-processing or description), by crop:")
        for (crop, category), n in sorted(failures.items()):
            print(f"    crop {crop:>4}: {n:3d}  {category}")
    out["later_failures"] = {f"{c} | {m}": n for (c, m), n in failures.items()}

    c = consistency(scans, settings)
    print(f"\n(b) detector consistency: capture 10's points in capture 08's frame (ICP of the faces within "
          f"{settings.region:g} mm of the nose tip; {c.people} people; median ICP inlier RMSE {c.icp_rmse_median:.2f} mm)")
    print("  point   median mm   90th pct mm")
    for k in SHORT.values():
        print(f"  {k:<6}  {c.median[k]:9.2f}   {c.p90[k]:11.2f}")
    out["consistency"] = dataclasses.asdict(c)

    rows = [separation(scans, crop, alpha, len(scans)) for crop in settings.crops for alpha in settings.alphas]
    print("\n(c, e) 3PRL points: mean distance between corresponding points after Kabsch (mm), same person (08 vs 10)"
          " against as many pairs of different people")
    print("  crop  alpha  people  genuine  impostor  imp<gen.med  found-both gen/imp  rank-1 described / all")
    for r in rows:
        print(f"  {_crop_name(r.crop):>4}  {r.alpha:5g}  {r.described:6d}  {r.genuine_median:7.2f}  "
              f"{r.impostor_median:8.2f}  {r.impostors_below_genuine_median:11.2f}  {r.genuine_found_both:8.2f} / "
              f"{r.impostor_found_both:.2f}  {r.rank1_described:6.3f} / {r.rank1_all:.3f}")
    out["separation"] = [dataclasses.asdict(r) for r in rows]
    for r in rows:
        if r.crop != settings.default_crop or not r.genuine_per_level:
            continue
        print(f"\n(c) per level, crop {_crop_name(r.crop)}, alpha {r.alpha:g}: mean distance genuine / impostor "
              "(mm) and their ratio")
        print("  k  " + " ".join(f"{k + 1:>5d}" for k in range(len(r.genuine_per_level))))
        print("  gen" + " ".join(f"{v:5.1f}" for v in r.genuine_per_level))
        print("  imp" + " ".join(f"{v:5.1f}" for v in r.impostor_per_level))
        print("  i/g" + " ".join(f"{i / g:5.2f}" for g, i in zip(r.genuine_per_level, r.impostor_per_level)))

    borders = [b for s in everything for b in s.borders]
    print("\n(d, e) the border: scans whose outer border's lowest U3 lies below the last level (the level is cut)")
    print("  crop  scans  median excess mm  10th pct  " + "  ".join(f"cut@{a:g}" for a in settings.alphas)
          + "  " + "  ".join(f"any@{a:g}" for a in settings.alphas))
    out["border"] = {"rows": [dataclasses.asdict(b) for b in borders], "summary": {}}
    for crop in settings.crops:
        sel = [b for b in borders if b.crop == crop]
        if not sel:
            continue
        e = np.array([b.outer_excess for b in sel])
        anyb = np.array([b.any_excess for b in sel])
        cut = {a: int((e < a).sum()) for a in settings.alphas}
        cut_any = {a: int((anyb < a).sum()) for a in settings.alphas}
        print(f"  {_crop_name(crop):>4}  {len(sel):5d}  {np.median(e):16.1f}  {np.percentile(e, 10):8.1f}  "
              + "  ".join(f"{cut[a]:>{len(f'cut@{a:g}')}d}" for a in settings.alphas) + "  "
              + "  ".join(f"{cut_any[a]:>{len(f'any@{a:g}')}d}" for a in settings.alphas))
        out["border"]["summary"][_crop_name(crop)] = {"scans": len(sel), "median_excess": float(np.median(e)),
                                                     "p10_excess": float(np.percentile(e, 10)),
                                                     "cut": {f"{a:g}": cut[a] for a in settings.alphas},
                                                     "cut_any_border": {f"{a:g}": cut_any[a] for a in settings.alphas}}

    cleanings = [s.cleaning for s in everything if s.cleaning is not None]
    if cleanings:
        names = [s[0] for s in cleanings[0].steps]
        print(f"\n(f) cleaning (raw-scan preset, crop {_crop_name(settings.default_crop)}): after each step, median "
              f"over {len(cleanings)} scans (and the total change over them)")
        print("  step                  vertices   area mm^2   removed area (sum over scans)")
        summary = []
        for k, name in enumerate(names):
            v = np.median([c.steps[k][1] for c in cleanings])
            a = np.median([c.steps[k][2] for c in cleanings])
            removed = sum(c.steps[k - 1][2] - c.steps[k][2] for c in cleanings) if k else 0.0
            print(f"  {name:<20}  {v:8.0f}  {a:10.0f}   {removed:12.0f}")
            summary.append({"step": name, "median_vertices": float(v), "median_area": float(a),
                            "removed_area_total": float(removed)})
        out["cleaning"] = {"summary": summary, "rows": [dataclasses.asdict(c) for c in cleanings]}
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--uoy-dir", type=Path, default=os.environ.get("TPRL_UOY_DIR"),
                        help="the scans (*.obj; default $TPRL_UOY_DIR)")
    parser.add_argument("--people", type=int, default=None, help="the first N people only (default: all)")
    parser.add_argument("--out", type=Path, default=Path("results/uoy_diagnosis"))
    args = parser.parse_args(argv)
    if args.uoy_dir is None:
        parser.error("give --uoy-dir or set TPRL_UOY_DIR")
    settings = Settings()
    chosen = people(args.uoy_dir, settings, args.people)
    if not chosen:
        parser.error(f"no person of {args.uoy_dir} has both captures (NNNNN-08-*.obj and NNNNN-10-*.obj)")
    start = time.perf_counter()
    scans = {}
    for i, (person, paths) in enumerate(chosen, 1):
        scans[person] = {c: process_scan(paths[c], settings) for c in CAPTURES}
        status = " ".join(f"{c}:{scans[person][c].detection.category[:30]}" for c in CAPTURES)
        print(f"[{i:3d}/{len(chosen)}] {person}  {status}  {time.perf_counter() - start:.0f} s", flush=True)
    seconds = time.perf_counter() - start
    note = ("all people" if args.people is None else f"the first {len(chosen)} people (--people {args.people})")
    out = report(scans, settings, seconds, note)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "diagnosis.json").write_text(json.dumps(out, indent=1, default=str))
    config = {"uoy_dir": str(args.uoy_dir), "people": args.people, "out": str(args.out), "version": __version__,
              "settings": dataclasses.asdict(settings),
              "preprocess": {_crop_name(c): PreprocessConfig.for_raw_scans(crop_radius=c).to_dict()
                             for c in settings.crops},
              "descriptor": {f"{a:g}": DescriptorConfig(alpha=a).to_dict() for a in settings.alphas}}
    (args.out / "config.json").write_text(json.dumps(config, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
