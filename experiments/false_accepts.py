"""Which faces hold the false accepts of a verification threshold: the impostor pairs a metric accepts at a FAR.

    python experiments/false_accepts.py STUDY_DIR --metric fusion+s [--metric baseline_region_icp ...] \
        [--far 0.001] [--out DIR]

``STUDY_DIR`` is the folder ``tprl study --protocol identification`` wrote
(its ``distances_<metric>.npz``: gallery x probes, rows and columns labelled
by scan, ``SUBJECT_EXii``).  For each metric the threshold is the one of
:func:`tprl.evaluation.verification_rate` (the largest distance at which at
most ``far`` of the impostor pairs are accepted); printed and written
(``false_accepts.md``, ``false_accepts.json``, ``false_accepts.png``): every
impostor pair accepted there (gallery scan, probe scan, distance), the false
accepts counted by gallery face and by probe expression, and the genuine pairs
rejected there counted by probe expression.  A gallery face that holds many
false accepts is one whose distances are small to everyone (what Z-norm
removes); a probe expression that holds them, one that a probe's distances
shrink under (what T-norm removes).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from tprl.distances import load_distance_matrix
from tprl.errors import TprlError
from tprl.evaluation import verification_rate
from tprl.io import write_text_atomic


def split_label(label: str) -> tuple[str, str]:
    """``"F0001_HA04"`` -> ``("F0001", "HA04")``: a scan's subject and its expression with intensity."""
    subject, _, expression = label.rpartition("_")
    return subject, expression


def false_accepts(D, gallery_labels, probe_labels, far: float) -> dict:
    """The threshold of ``verification_rate`` at ``far``, the impostor pairs it accepts and the genuine ones it rejects.

    Parameters
    ----------
    D : (n_gallery, n_probes) array_like
    gallery_labels, probe_labels : sequence of str
        Scan labels ``SUBJECT_EXii``.
    far : float

    Returns
    -------
    dict
        ``threshold``, ``vr``, ``n_impostor``, ``accepted`` (list of
        ``(gallery label, probe label, distance)``, nearest first) and
        ``rejected`` (the genuine pairs above the threshold, the same way).
    """
    D = np.asarray(D, dtype=np.float64)
    g_subject = np.array([split_label(s)[0] for s in gallery_labels])
    p_subject = np.array([split_label(s)[0] for s in probe_labels])
    genuine = g_subject[:, None] == p_subject[None, :]
    impostor = np.sort(D[~genuine])
    allowed = int(np.floor(far * impostor.size + 1e-9))
    # the largest threshold accepting at most `allowed` impostors: below the (allowed + 1)-th smallest
    threshold = impostor[allowed] if allowed < impostor.size else np.inf
    accept = D < threshold
    pairs = lambda mask: sorted(((gallery_labels[i], probe_labels[j], float(D[i, j]))
                                 for i, j in zip(*np.nonzero(mask))), key=lambda t: t[2])
    vr = verification_rate(D, g_subject, p_subject, far=far)
    return {"threshold": float(threshold), "vr": vr, "n_impostor": int(impostor.size),
            "accepted": pairs(accept & ~genuine), "rejected": pairs(~accept & genuine)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path, help="a folder written by tprl study --protocol identification")
    parser.add_argument("--metric", action="append", required=True, help="a metric of the study (repeat)")
    parser.add_argument("--far", type=float, default=0.001)
    parser.add_argument("--out", type=Path, help="output folder (default: the study folder)")
    args = parser.parse_args(argv)
    out = args.out or args.study
    results, lines = {}, [f"# False accepts at FAR {args.far:g}", "", f"Study `{args.study}`.", ""]
    for metric in args.metric:
        path = args.study / f"distances_{metric}.npz"
        if not path.is_file():
            print(f"error: {path} does not exist (is {metric!r} a metric of this study?)", file=sys.stderr)
            return 2
        matrix = load_distance_matrix(path)
        try:
            r = false_accepts(matrix.values, matrix.labels, matrix.columns, args.far)
        except TprlError as exc:
            print(f"error: {path}: {exc}", file=sys.stderr)
            return 2
        by_gallery = Counter(g for g, _, _ in r["accepted"])
        by_expression = Counter(split_label(p)[1][:2] for _, p, _ in r["accepted"])
        rejected = Counter(split_label(p)[1][:2] for _, p, _ in r["rejected"])
        r.update(by_gallery=dict(by_gallery.most_common()), by_expression=dict(by_expression.most_common()),
                 rejected_by_expression=dict(rejected.most_common()))
        results[metric] = r
        lines += [f"## {metric}", "",
                  f"VR {r['vr']:.3f} at threshold {r['threshold']:.4g}: {len(r['accepted'])} of {r['n_impostor']} "
                  f"impostor pairs accepted, {len(r['rejected'])} genuine pairs rejected.", "",
                  "False accepts by gallery face: " + ", ".join(f"{k} {v}" for k, v in by_gallery.most_common()),
                  "", "False accepts by probe expression: " +
                  ", ".join(f"{k} {v}" for k, v in by_expression.most_common()),
                  "", "Genuine pairs rejected by probe expression: " +
                  ", ".join(f"{k} {v}" for k, v in rejected.most_common()), "",
                  "| gallery | probe | distance |", "| --- | --- | ---: |"]
        lines += [f"| {g} | {p} | {d:.4g} |" for g, p, d in r["accepted"]]
        lines.append("")
    text = "\n".join(lines)
    out.mkdir(parents=True, exist_ok=True)
    _figure(results, args.far, out / "false_accepts.png")
    write_text_atomic(out / "false_accepts.json", json.dumps({"far": args.far, "metrics": results}, indent=2) + "\n")
    write_text_atomic(out / "false_accepts.md", text)
    print(text)
    return 0


def _figure(results: dict, far: float, path: Path) -> None:
    """Per metric: false accepts by gallery face (top 10) and by probe expression, genuine rejects by expression."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(11, 2.8 * len(results)), squeeze=False)
    for row, (metric, r) in zip(axes, results.items()):
        top = list(r["by_gallery"].items())[:10]
        row[0].barh([k for k, _ in top][::-1], [v for _, v in top][::-1], color="tab:red")
        row[0].set_title(f"{metric}: false accepts by gallery face", fontsize=9)
        expressions = sorted(set(r["by_expression"]) | set(r["rejected_by_expression"]))
        x = np.arange(len(expressions))
        row[1].bar(x - 0.2, [r["by_expression"].get(e, 0) for e in expressions], 0.4, label="false accepts",
                   color="tab:red")
        row[1].bar(x + 0.2, [r["rejected_by_expression"].get(e, 0) for e in expressions], 0.4,
                   label="genuine rejected", color="tab:blue")
        row[1].set_xticks(x, expressions)
        row[1].set_title(f"{metric}: by probe expression (VR {r['vr']:.3f} at FAR {far:g})", fontsize=9)
        row[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
