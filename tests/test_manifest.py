"""The manifest reader (tprl.data.manifest): what a row means, and one clear error, naming the file and the line, for
every row it cannot take.  The files a row names are listed, not read, so empty files stand for them here."""

from __future__ import annotations

import logging
import re

import pytest

from tprl.cli import main
from tprl.data.manifest import manifest_dataset
from tprl.errors import MeshFormatError
from tprl.study import StudyConfig, load_source

HEADER = "mesh,landmarks,subject,expression"


def _manifest(folder, rows, header=HEADER):
    """Write scans.csv with ``rows`` (lists of cells), and an empty file for every mesh and landmark path."""
    lines = [header]
    for row in rows:
        for cell in row[:2]:
            if cell and not (folder / cell).exists():
                (folder / cell).write_bytes(b"")
        lines.append(",".join(row))
    path = folder / "scans.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _scans(subjects=("M0001", "F0002", "M0003"), expressions=("NE", "AN"), intensity=None):
    rows = []
    for s in subjects:
        for e in expressions:
            name = f"{s}_{e}"
            rows.append([f"{name}.obj", f"{name}.lmk", s, e] + ([] if intensity is None else
                                                                ["0" if e == "NE" else str(intensity)]))
    return rows


def _refused_by_the_study(path, tmp_path, capsys, *options) -> str:
    """``tprl study`` on the manifest: exit status 2, nothing written, and its one-line message."""
    out = tmp_path / "out"
    code = main(["study", "--source", "manifest", "--manifest", str(path), "--no-cache", *options,
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    lines = [line for line in err.splitlines() if line.startswith("tprl: error: ")]
    assert len(lines) == 1, err
    return lines[0].removeprefix("tprl: error: ")


# ---------------------------------------------------------------- labels that are not printable text


@pytest.mark.parametrize("cell, character", [("M0001\0", "U+0000"), ("M00\x1b01", "U+001B"), ("M0001\u200b", "U+200B")])
def test_a_label_with_a_control_or_invisible_character_is_refused_naming_its_line(tmp_path, capsys, cell, character):
    rows = _scans()
    rows[3][2] = cell  # F0002's AN row: it made another subject, without a word
    path = _manifest(tmp_path, rows)
    message = rf"^{re.escape(str(path))}, line 5: the subject cell '.*' holds the non-printable character {re.escape(character)}"
    with pytest.raises(MeshFormatError, match=message + ": remove it$"):
        manifest_dataset(path)
    assert re.match(message, _refused_by_the_study(path, tmp_path, capsys))
    skipped = manifest_dataset(path, skip_bad=True)  # only that row is left out
    assert len(skipped) == 5 and skipped.subjects == ("M0001", "F0002", "M0003")
    assert "line 5" in skipped.skipped[0].reason and "\0" not in skipped.skipped[0].reason


def test_a_nul_in_a_path_is_refused_as_a_character_not_as_a_missing_file(tmp_path):
    rows = _scans()
    path = _manifest(tmp_path, rows)
    path.write_text(path.read_text().replace("M0003_AN.obj", "M0003_AN\0.obj"))
    with pytest.raises(MeshFormatError, match=r"line 7: the mesh cell 'M0003_AN\\x00\.obj' holds the non-printable "
                                              r"character U\+0000"):
        manifest_dataset(path)


def test_printable_unicode_labels_and_paths_are_fine(tmp_path):
    rows = [["visage é.obj", "", "Zoë", "NE"], ["visage 2.obj", "", "Zoë", "HA"], ["x.obj", "", "Åsa", "NE"]]
    data = manifest_dataset(_manifest(tmp_path, rows))
    assert data.subjects == ("Zoë", "Åsa")


# ---------------------------------------------------------------- quotes


def test_an_unclosed_quote_is_named_at_the_line_that_opens_it(tmp_path, capsys):
    rows = _scans(subjects=[f"S{k:03d}" for k in range(25)])  # 50 rows: the quote would swallow them all
    path = _manifest(tmp_path, rows)
    path.write_text(path.read_text().replace("S000_NE.obj", '"S000_NE.obj', 1))
    expected = (f"{path}, line 2: the quote that opens the 'mesh' field is not closed on its line (the field runs to "
                "the end of the file, swallowing every row after it): close the quote, or remove it")
    with pytest.raises(MeshFormatError) as info:
        manifest_dataset(path)
    assert str(info.value) == expected
    assert _refused_by_the_study(path, tmp_path, capsys) == expected


def test_a_quote_closed_on_a_later_line_is_named_too(tmp_path):
    path = _manifest(tmp_path, _scans())
    lines = path.read_text().splitlines()
    lines[2] = lines[2].replace("M0001_AN.lmk", '"M0001_AN.lmk')
    lines[4] = lines[4].replace("F0002_AN.lmk", 'F0002_AN.lmk"')
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(MeshFormatError, match=r"line 3: the quote that opens the 'landmarks' field is not closed on "
                                              r"its line \(the field runs on to line 5, swallowing the rows up to it\)"):
        manifest_dataset(path)


def test_a_field_too_long_for_csv_inside_an_open_quote_is_named_at_its_quote(tmp_path):
    path = _manifest(tmp_path, _scans())
    text = path.read_text().replace("M0001_AN.obj", '"M0001_AN.obj', 1)
    path.write_text(text + ("x" * 1000 + "\n") * 200)  # 200,000 characters in one field: the csv module's limit
    with pytest.raises(MeshFormatError, match=r"line 3: the quote that opens the 'mesh' field is not closed"):
        manifest_dataset(path)


def test_quoted_cells_on_their_line_are_read(tmp_path):
    path = _manifest(tmp_path, [['"a, b.obj"', "", '"S1"', "NE"], ["c.obj", "", "S2", '"NE"']])
    (tmp_path / "a, b.obj").write_bytes(b"")
    data = manifest_dataset(path)
    assert data.subjects == ("S1", "S2") and data.infos[0].source.endswith("a, b.obj")


# ---------------------------------------------------------------- paths


def test_a_mesh_path_that_is_a_folder_says_so(tmp_path, capsys):
    rows = _scans()
    (tmp_path / "scans").mkdir()
    rows[2][0] = "scans"
    path = _manifest(tmp_path, rows)
    expected = f"{path}, line 4: mesh file {tmp_path / 'scans'} is a folder, not a file: name the mesh file itself"
    with pytest.raises(MeshFormatError) as info:
        manifest_dataset(path)
    assert str(info.value) == expected
    assert _refused_by_the_study(path, tmp_path, capsys) == expected


def test_a_missing_file_says_where_a_relative_path_is_read_from(tmp_path):
    rows = _scans()
    path = _manifest(tmp_path, rows)
    (tmp_path / "F0002_NE.lmk").unlink()
    with pytest.raises(MeshFormatError, match=rf"line 4: landmarks file .*F0002_NE\.lmk does not exist \(a relative "
                                              rf"path is read from the manifest's folder, {re.escape(str(tmp_path))}\)"):
        manifest_dataset(path)


# ---------------------------------------------------------------- rows without an intensity


def test_rows_of_one_expression_without_intensity_are_one_scan_each_never_copies(tmp_path, capsys):
    # the four AN intensities of a subject, listed without the column: four rows, one name
    rows = [["M0001_NE.obj", "", "M0001", "NE"]] + [[f"M0001_AN{i}.obj", "", "M0001", "AN"] for i in range(1, 5)]
    rows += [["F0002_NE.obj", "", "F0002", "NE"], ["F0002_AN.obj", "", "F0002", "AN"]]
    path = _manifest(tmp_path, rows)
    expected = (f"{path}, line 4: a second AN scan of subject 'M0001' (the first is on line 3) and no intensity to "
                "tell them apart: both would be 'M0001_AN04'; give each expressive scan its intensity, 1 to 4, in an "
                "intensity column")
    with pytest.raises(MeshFormatError) as info:
        manifest_dataset(path)
    assert str(info.value) == expected
    assert _refused_by_the_study(path, tmp_path, capsys) == expected
    kept = manifest_dataset(path, skip_bad=True)  # the first is kept, the others skipped with the reason
    assert [i.key for i in kept.infos] == ["M0001_NE00", "M0001_AN04", "F0002_NE00", "F0002_AN04"]
    assert [s.reason.split(": ", 1)[0] for s in kept.skipped] == [f"{path}, line {n}" for n in (4, 5, 6)]
    # with the column, the same rows are four scans
    labelled = [r + [str(k)] for r, k in zip(rows, (0, 1, 2, 3, 4, 0, 4))]
    data = manifest_dataset(_manifest(tmp_path, labelled, header=HEADER + ",intensity"))
    assert [i.key for i in data.infos][:5] == ["M0001_NE00", "M0001_AN01", "M0001_AN02", "M0001_AN03", "M0001_AN04"]


def test_a_row_without_intensity_is_at_the_intensity_it_is_listed_with_and_the_study_s(tmp_path, caplog):
    path = _manifest(tmp_path, _scans())
    with caplog.at_level(logging.INFO, logger="tprl.data"):
        data = manifest_dataset(path)
    assert [(i.expression, i.intensity) for i in data.infos] == [("NE", 0), ("AN", 4)] * 3
    assert any("3 expressive rows give no intensity; each is one scan at intensity 4" in r.getMessage()
               for r in caplog.records)
    assert {i.intensity for i in manifest_dataset(path, intensity=2).infos} == {0, 2}
    # the study lists its manifest at its (first) intensity: every scan is in its selection
    for intensity in (2, (1, 3)):
        config = StudyConfig.from_options(source="manifest", manifest=str(path), expressions=("NE", "AN"),
                                          intensity=intensity)
        selected = load_source(config)
        assert len(selected) == 6 and {i.intensity for i in selected.infos} == {0, 2 if intensity == 2 else 1}
    with pytest.raises(ValueError, match="intensity must be an integer from 1 to 4, got 0"):
        manifest_dataset(path, intensity=0)


def test_a_duplicate_is_refused_when_either_row_lacks_its_intensity(tmp_path):
    rows = [r + [i] for r, i in zip(_scans(subjects=("M0001",)), ("0", "4"))]
    rows.append(["M0001_AN_again.obj", "", "M0001", "AN", ""])
    path = _manifest(tmp_path, rows, header=HEADER + ",intensity")
    with pytest.raises(MeshFormatError, match=r"line 4: a second AN scan of subject 'M0001' \(the first is on line 3\)"):
        manifest_dataset(path)


def test_rows_that_give_the_same_labels_explicitly_are_all_listed(tmp_path):
    # two neutral captures of a subject, two sessions of one expression: as FRGC's repeated sessions
    rows = [["a.obj", "", "S1", "NE", ""], ["b.obj", "", "S1", "NE", "0"], ["c.obj", "", "S1", "HA", "4"],
            ["d.obj", "", "S1", "HA", "4"], ["e.obj", "", "S2", "NE", ""]]
    data = manifest_dataset(_manifest(tmp_path, rows, header=HEADER + ",intensity"))
    assert [i.key for i in data.infos] == ["S1_NE00", "S1_NE00", "S1_HA04", "S1_HA04", "S2_NE00"]
