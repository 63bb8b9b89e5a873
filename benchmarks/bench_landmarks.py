"""Landmark detection: error (mm) of the detected reference points against the truth, refusals, speed.

Three kinds of faces, each with its own truth:

- ``builtin-raw``: built-in faces with every raw-scan artifact (spikes, eye and
  brow holes, a coarse 3,000-vertex range-image resampling, depth noise, a
  fragment, a ragged border) in a random pose (any rotation, 50 mm shift);
  the truth is the generator's landmarks, carried through the artifacts;
- ``surrey``: Surrey Face Model faces (identities and expressions drawn from
  the model) in a random pose; the truth is the model's vertices 177, 610
  and 114 (the model folder's README).  Skipped without the model;
- ``bu3dfe-files``: built-in faces written in BU-3DFE's formats (``.wrl`` and
  ``.bnd``, as the tests write them), read back by the BU-3DFE reader; the
  truth is the ``.bnd`` rows of the outer eye corners and the nose tip's vertex.

Every scan goes through :func:`tprl.landmarks.with_detected_landmarks` (the
raw-scan cleaning, then :func:`tprl.landmarks.detect`).  Printed per set:
the scans, refusals (with their reasons), the median, 95th percentile and
maximum error of each point, its mean offset in the face's frame (across:
from the right to the left eye corner; up: from the nose tip towards the
corners' midpoint; out: towards the nose; a large mean offset is a
systematic difference, such as another definition of the landmark), the scans with a point wrong by more than 15 mm
that were *not* refused (the target: none), and the median detection time.
The detector was designed and its options chosen on built-in faces only:
the Surrey faces are another population.

Run::

    python benchmarks/bench_landmarks.py [--scans 75] [--seed 0] [--sfm-dir DIR] [--json OUT.json]

The timing line at the end times :func:`tprl.landmarks.detect` alone on
clean 10,000-vertex built-in faces (the target: 0.5 s each on this machine).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from tprl.data.artifacts import Artifacts
from tprl.data.synthetic import synthetic_face, synthetic_population
from tprl.errors import TprlError
from tprl.landmarks import detect, with_detected_landmarks
from tprl.mesh import REFERENCE_LANDMARKS

#: An error above this (mm) must never pass silently.
SILENT_LIMIT = 15.0


def _face_frame(truth):
    """Rows: across (right to left eye corner), up (nose tip to the corners' midpoint), out (towards the nose)."""
    across = truth[1] - truth[0]
    across /= np.linalg.norm(across)
    up = (truth[0] + truth[1]) / 2 - truth[2]
    up -= (up @ across) * across
    up /= np.linalg.norm(up)
    out = np.cross(across, up)
    if out @ (truth[2] - (truth[0] + truth[1]) / 2) < 0:
        out = -out
    return np.stack([across, up, out])


def _evaluate(name, scans, truth_of):
    """Detect on every scan; the errors (n, 3), their mean in the face's frame, the refusals and the times."""
    errors, offsets, refused, times, silent = [], [], [], [], []
    for scan in scans:
        truth = truth_of(scan)
        start = time.perf_counter()
        try:
            _, found = with_detected_landmarks(scan.mesh)
        except TprlError as error:
            refused.append(f"{scan.key}: {str(error).split(': ', 2)[-1]}")
            continue
        times.append(time.perf_counter() - start)
        e = np.linalg.norm(found.as_array() - truth, axis=1)
        errors.append(e)
        offsets.append((found.as_array() - truth) @ _face_frame(truth).T)
        if e.max() > SILENT_LIMIT:
            silent.append(f"{scan.key}: {np.round(e, 1).tolist()} (confidence {found.confidence:.2f})")
    errors = np.array(errors).reshape(-1, 3)
    return {"set": name, "scans": len(scans), "refused": refused, "silent_over_15mm": silent,
            "median": np.median(errors, axis=0).tolist() if len(errors) else None,
            "p95": np.percentile(errors, 95, axis=0).tolist() if len(errors) else None,
            "max": errors.max(axis=0).tolist() if len(errors) else None,
            "mean_offset": np.mean(offsets, axis=0).tolist() if offsets else None,
            "seconds_median": float(np.median(times)) if times else None}


def _print(result):
    print(f"\n{result['set']}: {result['scans']} scans, {len(result['refused'])} refused, "
          f"{len(result['silent_over_15mm'])} wrong by more than {SILENT_LIMIT:g} mm without a refusal")
    if result["median"] is not None:
        print(f"  {'point':<16} {'median':>7} {'p95':>7} {'max':>7}   mean offset: across, up, out (mm)")
        for i, name in enumerate(REFERENCE_LANDMARKS):
            offset = " ".join(f"{v:+6.2f}" for v in result["mean_offset"][i])
            print(f"  {name:<16} {result['median'][i]:7.2f} {result['p95'][i]:7.2f} {result['max'][i]:7.2f}"
                  f"   {offset}")
        print(f"  detection with cleaning: {result['seconds_median']:.2f} s per scan (median)")
    for line in result["refused"][:8]:
        print(f"  refused {line}")
    for line in result["silent_over_15mm"]:
        print(f"  SILENT {line}")


def _spread(population, count):
    """``count`` scans spread evenly over a population (every subject, every expression)."""
    index = np.linspace(0, len(population) - 1, min(count, len(population))).round().astype(int)
    return [population[int(i)] for i in index]


def builtin_raw(count, seed):
    faces = synthetic_population(max(1, -(-count // 25)), seed=seed, artifacts=Artifacts.raw())
    return _evaluate("builtin-raw", _spread(faces, count), lambda s: s.mesh.landmark_points())


def surrey(count, seed, sfm_dir):
    from tprl.data.sfm import sfm_population

    faces = sfm_population(max(1, -(-count // 25)), sfm_dir=sfm_dir, seed=seed,
                           artifacts=Artifacts(rotation=180.0, translation=50.0))
    return _evaluate("surrey", _spread(faces, count), lambda s: s.mesh.landmark_points())


def bu3dfe_files(count, seed):
    from tprl.data.bu3dfe import bu3dfe_dataset, write_bu3dfe

    faces = _spread(synthetic_population(max(1, -(-count // 25)), seed=seed), count)
    with tempfile.TemporaryDirectory() as root:
        write_bu3dfe(faces, root)
        data = bu3dfe_dataset(root)
        scans = [data[i] for i in range(len(data))]
    # the .bnd rows of the outer eye corners (4, 12), and the nose tip the reader puts on the mesh
    return _evaluate("bu3dfe-files", scans,
                     lambda s: np.stack([s.annotation[4], s.annotation[12], s.landmarks["nose_tip"]]))


def timing(repeats=5):
    """Seconds of detect() alone on clean built-in faces of about 10,000 vertices."""
    times = []
    for k in range(repeats):
        mesh = synthetic_face(expression="HA", intensity=2, resolution=1.8,
                              artifacts=Artifacts(rotation=180.0), seed=k).mesh
        detect(mesh)  # the first call builds the templates
        start = time.perf_counter()
        detect(mesh)
        times.append(time.perf_counter() - start)
    return mesh.n_vertices, float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scans", type=int, default=75, help="scans per set (default 75)")
    parser.add_argument("--seed", type=int, default=0, help="population seed (default 0)")
    parser.add_argument("--sfm-dir", default=os.environ.get("TPRL_SFM_DIR", "../shared/data/sfm"))
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    results = [builtin_raw(args.scans, args.seed), bu3dfe_files(args.scans, args.seed)]
    if Path(args.sfm_dir).is_dir():
        results.append(surrey(args.scans, args.seed, args.sfm_dir))
    else:
        print(f"(no Surrey model at {args.sfm_dir}: the surrey set is skipped)")
    for result in results:
        _print(result)
    n, seconds = timing()
    print(f"\ndetect() alone: {seconds:.3f} s per {n}-vertex scan (median of 5)")
    if args.json:
        args.json.write_text(json.dumps({"seed": args.seed, "sets": results,
                                         "timing": {"vertices": n, "seconds": seconds}}, indent=2))


if __name__ == "__main__":
    main()
