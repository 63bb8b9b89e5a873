"""experiments/false_accepts.py: the threshold of verification_rate, the pairs it accepts and rejects, the files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
from false_accepts import false_accepts, main  # noqa: E402

from tprl.distances import DistanceMatrix  # noqa: E402
from tprl.errors import TprlError  # noqa: E402
from tprl.evaluation import verification_rate  # noqa: E402

GALLERY = ["A_NE00", "B_NE00"]
PROBES = ["A_HA04", "B_HA04", "A_SU04", "B_DI04"]
# genuine: (A, A_HA) 1.0, (B, B_HA) 3.0, (A, A_SU) 6.0, (B, B_DI) 2.5; impostors 2.0, 4.0, 5.0, 7.0
D = np.array([[1.0, 4.0, 6.0, 7.0],
              [2.0, 3.0, 5.0, 2.5]])


def test_the_threshold_accepts_at_most_far_of_the_impostors():
    # FAR 1/4 allows one of the four impostors: the 2.0 (B, A_HA), so the threshold is the next one, 4.0
    r = false_accepts(D, GALLERY, PROBES, 0.25)
    assert r["threshold"] == 4.0 and r["n_impostor"] == 4
    assert r["accepted"] == [("B_NE00", "A_HA04", 2.0)]
    assert r["rejected"] == [("A_NE00", "A_SU04", 6.0)]
    assert r["vr"] == pytest.approx(0.75) == verification_rate(D, ["A", "B"], ["A", "B", "A", "B"], far=0.25)


def test_a_far_below_one_impostor_is_not_measurable():
    with pytest.raises(TprlError, match="not measurable"):   # 4 impostors cannot measure a FAR of 1/5
        false_accepts(D, GALLERY, PROBES, 0.2)


def test_the_command_writes_its_report(tmp_path, capsys):
    DistanceMatrix(D, tuple(GALLERY), "fusion", column_labels=tuple(PROBES)).save_npz(tmp_path / "distances_fusion.npz")
    assert main([str(tmp_path), "--metric", "fusion", "--far", "0.25"]) == 0
    report = json.loads((tmp_path / "false_accepts.json").read_text())
    assert report["metrics"]["fusion"]["by_gallery"] == {"B_NE00": 1}
    assert report["metrics"]["fusion"]["rejected_by_expression"] == {"SU": 1}
    assert (tmp_path / "false_accepts.png").stat().st_size > 0
    assert "| B_NE00 | A_HA04 | 2 |" in (tmp_path / "false_accepts.md").read_text()
    assert main([str(tmp_path), "--metric", "nothing"]) == 2
    assert "distances_nothing.npz does not exist" in capsys.readouterr().err
    assert main([str(tmp_path), "--metric", "fusion", "--far", "0.2"]) == 2
    assert "not measurable" in capsys.readouterr().err
