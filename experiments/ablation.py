"""The ablations: retrieval over a K x M grid, and over the reference points, geodesics, extraction, alpha.

    python experiments/ablation.py [--config experiments/configs/ablation_synthetic.toml] [--out results/ablation]

A thin call of the library (``tprl ablate``); the results, the K x M heatmap
and the resolved config are written to ``--out`` (never committed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tprl.cli import main as tprl_main

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=HERE / "configs" / "ablation_synthetic.toml")
    parser.add_argument("--out", type=Path, default=Path("results") / "ablation")
    args = parser.parse_args(argv)
    return tprl_main(["ablate", "--config", str(args.config), "--out", str(args.out)])


if __name__ == "__main__":
    sys.exit(main())
