"""Reproduce the paper's study: Fig. 3 (the 30x30 distance matrix) and Fig. 4 (the retrieval table).

    python experiments/reproduce_paper.py [--config experiments/configs/study_synthetic.toml] [--out results/paper]

A thin call of the library: the config file holds every option (see
``tprl.study.StudyConfig``); the results, the figures and the resolved config
are written to ``--out`` (never committed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tprl.cli import main as tprl_main

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=HERE / "configs" / "study_synthetic.toml")
    parser.add_argument("--out", type=Path, default=Path("results") / "paper")
    parser.add_argument("--data-dir", help="the SFM folder or the BU-3DFE root, for those configs")
    args = parser.parse_args(argv)
    command = ["study", "--config", str(args.config), "--out", str(args.out)]
    if args.data_dir:
        command += ["--data-dir", args.data_dir]
    return tprl_main(command)


if __name__ == "__main__":
    sys.exit(main())
