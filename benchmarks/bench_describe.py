"""Benchmark of the 3PRL description on a real face mesh (prints a table; not a test).

The face is the Surrey Face Model's mean shape remeshed to about 12,000
vertices; K = 20 levels, M = 36 radial curves.

    python benchmarks/bench_describe.py [--sfm-dir DIR] [--repeat 7]

Targets on a 2-core machine (issue 3): the whole describe with heat geodesics
<= 0.35 s; the intersection stage alone (from the potential: level values,
C_e, frame, radial curves, their crossings with the levels) <= 30 ms.
"""

from __future__ import annotations

import argparse

from _common import print_table, sfm_raw_face, timed

from tprl.descriptor import describe, describe_stages, descriptor_from_stages
from tprl.preprocess import preprocess


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sfm-dir")
    parser.add_argument("--target-vertices", type=int, default=12000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)

    face = preprocess(sfm_raw_face(args.sfm_dir), target_vertices=args.target_vertices).mesh
    rows = []
    for extract in ("exact", "band"):
        t_all, d = timed(lambda: describe(face, extract=extract), args.repeat)
        stages = [describe_stages(face, extract=extract) for _ in range(args.repeat)]
        t_frame = sorted(s.seconds["levels_and_frame"] for s in stages)[len(stages) // 2]
        t_cross = sorted(timed(lambda: descriptor_from_stages(s), 1)[0] for s in stages)[len(stages) // 2]
        rows += [
            (f"describe ({extract}, heat), whole", t_all, 0.35),
            ("  geodesics (3 point sources, heat)", d.meta["seconds"]["geodesics"], None),
            (f"  intersection stage ({extract})", t_frame + t_cross, 0.03),
        ]
    print_table(rows, f"face: SFM mean shape remeshed to {face.n_vertices} vertices; K=20, M=36; "
                      f"median of {args.repeat} runs; {d.n_found} points found")


if __name__ == "__main__":
    main()
