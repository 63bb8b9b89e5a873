"""experiments/uoy_manifest.py: the split by person, on empty files named as the UoY captures are."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_SPEC = importlib.util.spec_from_file_location("uoy_manifest", REPO / "experiments" / "uoy_manifest.py")
um = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = um
_SPEC.loader.exec_module(um)


@pytest.fixture
def folder(tmp_path):
    # files are never opened: empty ones named as the repository's are enough
    for name in ("00024-08-mww28nnngy.obj", "00024-10-mww28nnngy.obj",   # dev-fit, both captures
                 "00071-08-fao26nnngy.obj", "00071-10-fao26nnngy.obj",   # the last dev-fit person
                 "00072-10-mai30bnngy.obj", "00072-08-mai30bnngy.obj",   # the first dev-test person
                 "00090-08-mhm25bnngy.obj",                              # one capture only: left out
                 "00119-08-map23ngngy.obj", "00119-10-map23ngngy.obj",   # the last dev person
                 "00120-08-mba30bnngy.obj", "00120-10-mba30bnngy.obj",   # held out
                 "00024-03-mww28nnngy.obj", "notes.txt"):                # another capture, another file
        (tmp_path / name).write_bytes(b"")
    return tmp_path


def _people(captures):
    return [(c.person, c.capture) for c in captures]


def test_each_split_has_its_people_only_with_capture_08_first(folder):
    captures = um.list_captures(folder)
    dev, left_out = um.split_captures(captures, "dev")
    assert _people(dev) == [("00024", "08"), ("00024", "10"), ("00071", "08"), ("00071", "10"),
                            ("00072", "08"), ("00072", "10"), ("00119", "08"), ("00119", "10")]
    assert left_out == ["00090 (capture 08 only)"]
    fit, _ = um.split_captures(captures, "dev-fit")
    test, _ = um.split_captures(captures, "dev-test")
    assert [c.person for c in fit] == ["00024", "00024", "00071", "00071"]
    assert [c.person for c in test] == ["00072", "00072", "00119", "00119"]
    assert _people(um.split_captures(captures, "heldout")[0]) == [("00120", "08"), ("00120", "10")]


def test_the_manifest_leaves_the_landmarks_to_detection(folder, tmp_path):
    out = tmp_path / "out" / "manifest.csv"
    assert um.main(["--uoy-dir", str(folder), "--split", "dev-test", "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [(r["subject"], r["expression"], r["landmarks"]) for r in rows] == [
        ("00072", "AN", ""), ("00072", "HA", ""), ("00119", "AN", ""), ("00119", "HA", "")]
    assert Path(rows[0]["mesh"]) == (folder / "00072-08-mai30bnngy.obj").resolve()
    assert not list(out.parent.glob("*.partial"))


def test_a_split_without_people_or_a_missing_folder_is_refused(folder, tmp_path):
    with pytest.raises(SystemExit, match="is not a folder"):
        um.main(["--uoy-dir", str(tmp_path / "absent"), "--out", str(tmp_path / "m.csv")])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit, match="no person of split 'dev' has both captures"):
        um.main(["--uoy-dir", str(empty), "--out", str(tmp_path / "m.csv")])
    with pytest.raises(ValueError, match="split must be one of"):
        um.split_captures([], "all")
