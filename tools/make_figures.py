"""Regenerate the pictures shown in the README, from the project's own code.

    python tools/make_figures.py [--out docs/images] [--quick]

(``make figures`` runs it.)  It writes:

- ``fig1_potential.png``: the geodesic potentials of the three reference points and
  their sum ``U3`` with its level curves, on the built-in average face (the paper's Fig. 1);
- ``fig2_description.png``: the level curves, radial curves and 3PRL points (Fig. 2);
- ``fig3_distance_matrix.png`` and ``fig4_retrieval.png``: the 30-face study of
  ``experiments/configs/study_synthetic.toml`` (Fig. 3 and Fig. 4), 3PRL metric only.

The study takes about a minute on two cores; ``--quick`` runs a small one
(2 subjects x 3 expressions) to try the script.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "experiments" / "configs" / "study_synthetic.toml"
#: PNG resolution: keeps every picture under 300 KB.
DPI = 85


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images", help="folder for the PNGs")
    parser.add_argument("--quick", action="store_true", help="a small study (2 subjects x 3 expressions)")
    args = parser.parse_args(argv)

    import tprl
    from tprl.data.synthetic import synthetic_face
    from tprl.preprocess import preprocess
    from tprl.study import StudyConfig, run_study
    from tprl.viz import (plot_description, plot_distance_matrix, plot_potentials, plot_retrieval_table,
                          save_figure)

    options = {**tomllib.loads(CONFIG.read_text())["study"], "metrics": ["hausdorff"]}
    options.pop("weights", None)  # the curve matchers' (make study computes them; the figures show hausdorff)
    if args.quick:
        options.update(subjects=2, expressions=["NE", "HA", "SU"])
    config = StudyConfig.from_dict(options)
    args.out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        path = args.out / name
        save_figure(fig, path, dpi=DPI)
        _drop_alpha(path)
        written.append(path)

    start = time.perf_counter()
    face = preprocess(synthetic_face().mesh, config.preprocess).mesh
    stages = tprl.describe_stages(face, config.descriptor)
    descriptor = tprl.describe(face, config.descriptor)
    save(plot_potentials(stages), "fig1_potential.png")
    save(plot_description(stages, descriptor, title=f"The average built-in face: K={config.descriptor.levels} "
                                                    f"levels x M={config.descriptor.lines} radial curves"),
         "fig2_description.png")

    result = run_study(config)
    save(plot_distance_matrix(result.matrices["hausdorff"], result.infos), "fig3_distance_matrix.png")
    save(plot_retrieval_table(result.retrieval["hausdorff"], result.infos, result.meshes, result.descriptors),
         "fig4_retrieval.png")
    for path in written:
        print(f"{path}: {path.stat().st_size / 1024:.0f} KB")
    print(f"{len(written)} figures in {time.perf_counter() - start:.0f} s")
    return 0


def _drop_alpha(path: Path) -> None:
    """Re-encode a PNG as RGB (matplotlib writes RGBA; the pictures are opaque): 10% smaller, lossless."""
    import io

    from PIL import Image

    from tprl.io import write_bytes_atomic

    with Image.open(path) as image:
        rgb = image.convert("RGB")
    buffer = io.BytesIO()
    rgb.save(buffer, format="PNG", optimize=True)
    write_bytes_atomic(path, buffer.getvalue())


if __name__ == "__main__":
    sys.exit(main())
