"""Are the built-in synthetic faces as different from each other as real ones? (prints a table)

Compares the synthetic population (:mod:`tprl.data.synthetic`) with the
Surrey Face Model population (:mod:`tprl.data.sfm`) on two figures, in mm:

* inter-subject: the mean vertex distance between two subjects' neutral
  faces after the closed-form rigid alignment (Kabsch) of corresponding
  vertices, averaged over all pairs of subjects;
* each expression: the mean displacement of its full-intensity (level 4) scan
  from the subject's neutral scan (same vertices, no alignment), averaged over
  subjects.

Region.  The synthetic face is a frontal mask (forehead to chin, cheek to
cheek) and is measured on all its vertices.  The SFM also wraps round the
sides of the head, so it is measured on the comparable region
(:func:`tprl.data.sfm.comparable_region`: the SFM mean face's vertices that
face the viewer and fall, seen from the front, inside the average synthetic
face's outline, nose tips together); the SFM figure on all its vertices is
printed too.  The issue's requirement: each synthetic figure within a factor
1.5 of the SFM one.

    python experiments/face_statistics.py [--sfm-dir DIR] [--subjects 30] [--seed 0] [--out out/face_statistics]

Writes ``statistics.json`` (the figures) and ``config.json`` (the resolved
options and the package version) to the output folder.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import tprl
from tprl.data.population import EXPRESSION_CODES, face_statistics
from tprl.data.scan import EXPRESSION_NAMES
from tprl.data.sfm import comparable_region, load_sfm, sfm_population
from tprl.data.synthetic import DEFAULT_RESOLUTION, synthetic_population

REPO = Path(__file__).resolve().parents[1]
LIMIT = 1.5


def _sfm_dir(arg):
    for candidate in (arg, os.environ.get("TPRL_SFM_DIR"), REPO.parent / "shared" / "data" / "sfm"):
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    sys.exit("face_statistics: no Surrey Face Model folder; pass --sfm-dir or set TPRL_SFM_DIR")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sfm-dir", help="Surrey Face Model folder (default: $TPRL_SFM_DIR, else ../shared/data/sfm)")
    parser.add_argument("--subjects", type=int, default=30, help="subjects per population (default 30)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resolution", type=float, default=DEFAULT_RESOLUTION, help="synthetic grid spacing, mm")
    parser.add_argument("--out", type=Path, default=REPO / "out" / "face_statistics")
    args = parser.parse_args(argv)
    folder = _sfm_dir(args.sfm_dir)

    start = time.perf_counter()
    synthetic = face_statistics(synthetic_population(args.subjects, seed=args.seed, resolution=args.resolution))
    t_synthetic = time.perf_counter() - start
    start = time.perf_counter()
    model = load_sfm(folder)
    region = comparable_region(model)
    population = sfm_population(args.subjects, sfm_dir=folder, seed=args.seed)
    sfm = face_statistics(population, region=region)
    sfm_all = face_statistics(population)
    t_sfm = time.perf_counter() - start

    rows = [("inter-subject (neutral, rigidly aligned)", synthetic.inter_subject, sfm.inter_subject,
             sfm_all.inter_subject)]
    for code in EXPRESSION_CODES:
        rows.append((f"{code} {EXPRESSION_NAMES[code]} (level 4 vs neutral)", synthetic.expression[code],
                     sfm.expression[code], sfm_all.expression[code]))

    print(f"{args.subjects} subjects per population, seed {args.seed}; mean vertex distances in mm")
    print(f"synthetic: all {synthetic.n_vertices} vertices ({t_synthetic:.1f} s); "
          f"SFM: {sfm.n_vertices} of {sfm_all.n_vertices} vertices in the comparable region ({t_sfm:.1f} s)")
    print(f"{'measure':<42} {'synthetic':>9} {'SFM':>7} {'ratio':>6}  {'within 1.5x':<11} {'SFM all':>7}")
    all_ok = True
    for name, a, b, c in rows:
        ratio = a / b
        ok = 1 / LIMIT <= ratio <= LIMIT
        all_ok &= ok
        print(f"{name:<42} {a:9.2f} {b:7.2f} {ratio:6.2f}  {'yes' if ok else 'NO':<11} {c:7.2f}")
    print("all within 1.5x" if all_ok else "NOT all within 1.5x")

    args.out.mkdir(parents=True, exist_ok=True)
    results = {
        "synthetic": synthetic.to_dict(), "sfm_region": sfm.to_dict(), "sfm_all": sfm_all.to_dict(),
        "ratios": {name: a / b for name, a, b, _ in rows}, "within_1_5": all_ok,
    }
    (args.out / "statistics.json").write_text(json.dumps(results, indent=2) + "\n")
    config = {"sfm_dir": str(folder), "subjects": args.subjects, "seed": args.seed,
              "resolution": args.resolution, "tprl_version": tprl.__version__}
    (args.out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
