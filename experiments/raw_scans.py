"""How close a raw scan's 3PRL description comes to the clean scan's (issue 13).

For each built-in face, three descriptions:

- ``clean``: the clean face, its given landmarks, the default pre-processing;
- ``raw, given``: the same face with every raw-scan artifact
  (:meth:`tprl.data.artifacts.Artifacts.raw`: spikes, eye and brow holes, a
  coarse 3,000-vertex range-image resampling, depth noise, a fragment, a
  ragged border, any pose), pre-processed as a raw scan
  (:meth:`tprl.preprocess.PreprocessConfig.for_raw_scans`), with the
  generator's landmarks carried through the artifacts;
- ``raw, detected``: the same raw scan with its reference points detected
  (:func:`tprl.landmarks.with_detected_landmarks`).

The raw descriptions are moved back into the clean face's frame by the
rigid motion of the artifacts' pose (recovered from the carried
landmarks), and compared point by point with the clean one: the mean and
95th percentile distance (mm) between corresponding 3PRL points found in
both, and the fraction of the clean face's points found.  With the default
last level (``alpha="boundary"``, the lowest ``U3`` on the mesh border), a
ragged border or a fragment torn from it moves every level of the raw scan;
``--alpha 100`` (a fixed span of 100 mm above the minimum of ``U3``, the
same for every scan) separates that from what the
pre-processing does.  As a yardstick of
what the raw-scan cleaning does, the raw scan with given landmarks is also
pre-processed with the default configuration (``raw, default
pre-processing``: no outlier or spike removal, no hole filling by size, no
upsampling).  A scan whose pre-processing or description fails is counted
and listed, not dropped silently.

Run from the repository root::

    python experiments/raw_scans.py [--faces 20] [--seed 0] [--alpha boundary|MM] [--out results/raw_scans]

It writes ``raw_scans.json`` and ``config.json`` to the output folder.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tprl import __version__
from tprl.data.artifacts import Artifacts
from tprl.data.synthetic import synthetic_population
from tprl.descriptor import DescriptorConfig, describe
from tprl.distances import kabsch
from tprl.errors import TprlError
from tprl.landmarks import with_detected_landmarks
from tprl.preprocess import PreprocessConfig, preprocess

NAMES = ("right_eye_outer", "left_eye_outer", "nose_tip", "right_eye_inner", "left_eye_inner")


def _describe(mesh, config: PreprocessConfig, alpha):
    return describe(preprocess(mesh, config).mesh, DescriptorConfig(alpha=alpha))


def _alpha(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _compare(clean, other, R, t):
    """Distances (mm) between the points found in both, after moving ``other`` by ``x -> R x + t``."""
    both = clean.mask & other.mask
    moved = other.points[both] @ R.T + t
    d = np.linalg.norm(moved - clean.points[both], axis=1)
    return d, float(both.sum() / max(clean.mask.sum(), 1))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--faces", type=int, default=20, help="built-in faces, spread over subjects and expressions")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--target-vertices", type=int, default=8000)
    parser.add_argument("--without", default="",
                        help="comma-separated artifacts of the raw preset to leave out, e.g. ragged,resample "
                             "(to see which one moves the points)")
    parser.add_argument("--alpha", type=_alpha, default="boundary",
                        help="the last level: 'boundary' (the default, the lowest U3 on the border, so it moves "
                             "with a ragged border) or a span in mm above the minimum of U3, the same for every scan")
    parser.add_argument("--out", type=Path, default=Path("results/raw_scans"))
    args = parser.parse_args(argv)
    off = {"fragment": False, "eye_holes": False, "brow_holes": False}
    changes = {name: off.get(name, 0) for name in filter(None, (w.strip() for w in args.without.split(",")))}
    subjects = max(1, -(-args.faces // 25))
    clean_faces = synthetic_population(subjects, seed=args.seed)
    raw_faces = synthetic_population(subjects, seed=args.seed, artifacts=Artifacts.raw(**changes))
    index = np.linspace(0, len(clean_faces) - 1, min(args.faces, len(clean_faces))).round().astype(int)
    plain = PreprocessConfig(target_vertices=args.target_vertices, remesh_iterations=5)
    raw = PreprocessConfig.for_raw_scans(target_vertices=args.target_vertices, remesh_iterations=5)
    kinds = ("raw, default pre-processing", "raw, given", "raw, detected")
    rows, found, start = {k: [] for k in kinds}, {k: [] for k in kinds}, time.perf_counter()
    refused = []
    for i in index:
        clean, scan = clean_faces[int(i)], raw_faces[int(i)]
        reference = _describe(clean.mesh, plain, args.alpha)
        # the pose of the artifacts, from the carried landmarks: clean = R raw + t
        R, t = kabsch(np.stack([scan.landmarks[n] for n in NAMES]), np.stack([clean.landmarks[n] for n in NAMES]))
        now = {}
        runs = {"raw, default pre-processing": (scan.mesh, plain), "raw, given": (scan.mesh, raw)}
        try:
            runs["raw, detected"] = (with_detected_landmarks(scan.mesh)[0], raw)
        except TprlError as error:
            refused.append(f"{scan.key} (raw, detected): {error}")
        for name, (mesh, config) in runs.items():
            try:
                d, fraction = _compare(reference, _describe(mesh, config, args.alpha), R, t)
            except TprlError as error:
                refused.append(f"{scan.key} ({name}): {error}")
                continue
            rows[name].append(d)
            found[name].append(fraction)
            now[name] = d.mean()
        print(f"{scan.key}: " + ", ".join(f"{n} {v:.2f} mm" for n, v in now.items()), flush=True)
    failed = {name: len(index) - len(values) for name, values in rows.items()}
    summary = {}
    for name, values in rows.items():
        if not values:
            continue
        d = np.concatenate(values)
        summary[name] = {"faces": len(values), "mean_mm": float(d.mean()), "p95_mm": float(np.percentile(d, 95)),
                         "per_face_mean_mm": [float(v.mean()) for v in values],
                         "found_fraction": float(np.mean(found[name]))}
    print(f"\n3PRL points of the raw scans against the clean scans ({len(index)} faces, seed {args.seed}, "
          f"alpha {args.alpha}, "
          f"{time.perf_counter() - start:.0f} s):")
    for name, s in summary.items():
        print(f"  {name:<28} mean {s['mean_mm']:.2f} mm, 95th percentile {s['p95_mm']:.2f} mm, "
              f"{s['found_fraction']:.1%} of the clean face's points found ({s['faces']} faces, "
              f"{failed[name]} failed)")
    for line in refused:
        print(f"  refused: {line}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "raw_scans.json").write_text(json.dumps({"summary": summary, "failed": failed, "refused": refused}, indent=2))
    (args.out / "config.json").write_text(json.dumps({**vars(args), "out": str(args.out), "version": __version__},
                                                     indent=2))


if __name__ == "__main__":
    main()
