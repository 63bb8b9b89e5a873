"""The study: a small run end to end, manifests, bad input, and no half-written report."""

from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np
import pytest

import tprl
from tprl.cli import main
from tprl.errors import TprlError
from tprl.io import write_landmarks, write_mesh
from tprl.preprocess import PreprocessConfig
from tprl.study import StudyConfig, each_scan, load_source, run_study, write_study

SMALL = dict(subjects=2, expressions=("NE", "HA", "SU"), target_vertices=3000, levels=8, lines=12)


@pytest.fixture(scope="module")
def small_result():
    return run_study(StudyConfig.from_options(**SMALL))


def test_small_study_measures_every_metric(small_result):
    r = small_result
    assert len(r.infos) == 6 and [i.subject for i in r.infos][:3] == [r.infos[0].subject] * 3
    assert set(r.measures) == {"hausdorff", "indexed", "baseline_mesh_icp", "baseline_unipolar",
                               "baseline_levels", "baseline_radial"}
    for name, m in r.measures.items():
        assert m["retrieval_queries"] == 4  # 2 neutral queries x 2 other scans
        assert 0 <= m["retrieval_errors"] <= 4 and 0 <= m["rank1"] <= 1 and 0 <= m["eer"] <= 1
        D = r.matrices[name].values
        np.testing.assert_array_equal(D, D.T)
        assert np.all(np.diag(D) == 0) and np.all(D[~np.eye(len(D), dtype=bool)] > 0)


def test_write_study_files(small_result, tmp_path):
    written = write_study(small_result, tmp_path / "out")
    names = {p.name for p in written}
    assert {"config.json", "report.json", "report.md", "fig3_distance_matrix.png", "fig4_retrieval.png",
            "distances_hausdorff.npz", "distances_hausdorff.csv", "distances_baseline_mesh_icp.csv"} <= names
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["metrics"]["hausdorff"].keys() >= {"retrieval_errors", "retrieval_queries", "rank1", "map", "eer"}
    assert report["config"]["subjects"] == 2
    assert len(report["retrieval"]["hausdorff"]) == 2
    assert not list((tmp_path / "out").glob(".partial*"))
    from PIL import Image

    for fig in ("fig3_distance_matrix.png", "fig4_retrieval.png"):
        image = np.asarray(Image.open(tmp_path / "out" / fig).convert("L"), dtype=float)
        assert min(image.shape) > 300 and image.std() > 10


def test_same_config_same_numbers(small_result, tmp_path):
    # a fresh cache: the faces are described again, not read back from the first run's entries
    again = run_study(StudyConfig.from_options(**SMALL, baselines=False, cache_dir=str(tmp_path / "fresh")))
    assert again.cache["hits"] == 0 and again.cache["misses"] == 3 * len(again.infos)  # mesh, potentials, descriptor
    np.testing.assert_array_equal(again.matrices["indexed"].values, small_result.matrices["indexed"].values)


def test_interrupted_write_leaves_no_report(small_result, tmp_path, monkeypatch):
    import tprl.viz

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(tprl.viz, "plot_retrieval_table", broken)
    with pytest.raises(RuntimeError):
        write_study(small_result, tmp_path / "out")
    assert not (tmp_path / "out" / "report.json").exists()
    assert list((tmp_path / "out").iterdir()) == []


def _manifest(tmp_path, small_result, extra_rows=()):
    rows = ["mesh,landmarks,subject,expression"]
    for k, (info, mesh) in enumerate(zip(small_result.infos, small_result.meshes)):
        write_mesh(tmp_path / f"s{k}.ply", mesh)
        write_landmarks(tmp_path / f"s{k}.lmk", {n: mesh.landmarks[n] for n in
                                                 ("right_eye_outer", "left_eye_outer", "nose_tip")})
        rows.append(f"s{k}.ply,s{k}.lmk,{info.subject},{info.expression}")
    rows += list(extra_rows)
    (tmp_path / "scans.csv").write_text("\n".join(rows) + "\n")
    return tmp_path / "scans.csv"


def test_manifest_study_and_bad_rows(small_result, tmp_path):
    path = _manifest(tmp_path, small_result, ["missing.ply,s0.lmk,X9,NE"])
    with pytest.raises(TprlError, match=r"scans.csv, line 8: mesh file .*missing.ply does not exist"):
        run_study(StudyConfig.from_options(source="manifest", manifest=str(path), **SMALL))
    r = run_study(StudyConfig.from_options(source="manifest", manifest=str(path), skip_bad=True, baselines=False,
                                           **SMALL))
    assert len(r.infos) == 6
    assert len(r.skipped) == 1 and "missing.ply" in r.skipped[0][1]


def test_a_manifest_is_used_whole_by_default_and_the_report_says_what_was_available(tmp_path, capsys):
    from tprl.data.synthetic import synthetic_population

    rows = ["mesh,landmarks,subject,expression"]
    scans = synthetic_population(7, seed=3).select(expressions=("NE", "HA"), intensities=(4,))
    for k, scan in enumerate(scans):
        write_mesh(tmp_path / f"s{k}.ply", scan.mesh)
        write_landmarks(tmp_path / f"s{k}.lmk", {n: scan.mesh.landmarks[n] for n in
                                                 ("right_eye_outer", "left_eye_outer", "nose_tip")})
        rows.append(f"s{k}.ply,s{k}.lmk,{scan.subject},{scan.expression}")
    (tmp_path / "scans.csv").write_text("\n".join(rows) + "\n")
    options = dict(source="manifest", manifest=str(tmp_path / "scans.csv"), expressions=("NE", "HA"),
                   target_vertices=2000, levels=6, lines=10, metrics=("indexed",), cache=False)
    whole = run_study(StudyConfig.from_options(**options))
    assert len({i.subject for i in whole.infos}) == 7 and whole.available == (14, 7)  # not the 6 of a population
    assert whole.report()["available"] == {"scans": 14, "subjects": 7}
    three = run_study(StudyConfig.from_options(subjects=3, **options))
    assert len({i.subject for i in three.infos}) == 3 and three.available == (14, 7)
    write_study(three, tmp_path / "out")
    assert "6 scans of 3 subjects used, of 14 scans of 7 subjects available" in (tmp_path / "out" / "report.md").read_text()
    # a generated population keeps its default of 6 subjects
    assert len(load_source(StudyConfig(expressions=("NE",))).subjects) == 6


@pytest.mark.parametrize("row, message", [
    ("s0.ply,s0.lmk,F0001,NE,extra", r"scans.csv, line 2: 5 fields, where the header names 4 columns"),
    ("s0.ply,s0.lmk,F0001," + "N" * 5000, r"scans.csv, line 2: a field of 5000 characters \(at most 4096"),
    ("s0.ply,s0.lmk,F0001," + "N" * 200_000, r"scans.csv, line 2: a field of more than 131072 characters"),
])
def test_a_malformed_manifest_row_is_a_clear_error(tmp_path, row, message):
    from tprl.data.manifest import manifest_dataset

    (tmp_path / "scans.csv").write_text("mesh,landmarks,subject,expression\n" + row + "\n")
    with pytest.raises(TprlError, match=message):
        manifest_dataset(tmp_path / "scans.csv")
    assert main(["study", "--source", "manifest", "--manifest", str(tmp_path / "scans.csv"),
                 "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def test_describe_and_study_build_the_same_mesh_and_points_from_a_file(tmp_path, capsys):
    """One config tree: with default options, tprl describe and tprl study pre-process and describe a file alike."""
    from tprl.cli import build_parser
    from tprl.cli.options import study_options
    from tprl.data.synthetic import synthetic_population
    from tprl.descriptor import load_descriptor
    from tprl.pipeline import prepare_file

    rows = ["mesh,landmarks,subject,expression"]
    for k, scan in enumerate(synthetic_population(2, seed=0).select(expressions=("NE", "HA"), intensities=(4,))):
        write_mesh(tmp_path / f"s{k}.ply", scan.mesh)
        write_landmarks(tmp_path / f"s{k}.lmk", {n: scan.mesh.landmarks[n] for n in
                                                 ("right_eye_outer", "left_eye_outer", "nose_tip")})
        rows.append(f"s{k}.ply,s{k}.lmk,{scan.subject},{scan.expression}")
    (tmp_path / "scans.csv").write_text("\n".join(rows) + "\n")
    args = build_parser().parse_args(["study", "--source", "manifest", "--manifest", str(tmp_path / "scans.csv"),
                                      "--metrics", "indexed", "--no-cache", "--out", str(tmp_path / "study")])
    config = StudyConfig.from_options(**study_options(args, {}))  # what tprl study runs
    assert (config.preprocess, config.descriptor) == (PreprocessConfig(), tprl.DescriptorConfig())
    study = run_study(config)
    assert [i.expression for i in study.infos] == ["NE", "HA", "NE", "HA"]

    assert main(["describe", str(tmp_path / "s0.ply"), "--landmarks", str(tmp_path / "s0.lmk"),
                 "-o", str(tmp_path / "s0.npz")]) == 0
    described = load_descriptor(tmp_path / "s0.npz")
    np.testing.assert_array_equal(described.points, study.descriptors[0].points)
    np.testing.assert_array_equal(described.mask, study.descriptors[0].mask)
    assert described.config == study.descriptors[0].config
    mesh, _ = prepare_file(tmp_path / "s0.ply", tmp_path / "s0.lmk")  # tprl describe's pre-processing
    np.testing.assert_array_equal(mesh.V, study.meshes[0].V)
    np.testing.assert_array_equal(mesh.F, study.meshes[0].F)
    assert abs(mesh.n_vertices - 8000) <= 400


def test_manifest_rows_without_landmarks_get_them_detected(tmp_path):
    from tprl.data.artifacts import Artifacts
    from tprl.data.manifest import manifest_dataset
    from tprl.data.synthetic import synthetic_face

    scans = [synthetic_face(expression=e, intensity=i, artifacts=Artifacts(rotation=90.0), seed=k)
             for k, (e, i) in enumerate([("NE", 0), ("HA", 3)])]
    write_mesh(tmp_path / "a.ply", scans[0].mesh)
    write_mesh(tmp_path / "b.ply", scans[1].mesh)
    write_landmarks(tmp_path / "b.lmk", {n: scans[1].landmarks[n] for n in ("right_eye_outer", "left_eye_outer",
                                                                            "nose_tip")})
    (tmp_path / "scans.csv").write_text("mesh,landmarks,subject,expression\na.ply,,S1,NE\nb.ply,b.lmk,S1,HA\n")
    data = manifest_dataset(tmp_path / "scans.csv")
    assert [len(data.content_files(i)) for i in range(2)] == [1, 2]  # a detected row is keyed on its mesh alone
    assert "detector" in data.reader
    detected, given = data[0], data[1]
    record = json.loads(detected.info.meta["landmarks"])
    assert record["source"] == "detected"
    e = np.linalg.norm(detected.mesh.landmark_points() - scans[0].mesh.landmark_points(), axis=1)
    assert e.max() < 6.0
    np.testing.assert_allclose(given.mesh.landmark_points(), scans[1].mesh.landmark_points(), atol=1e-9)


def test_study_with_detected_landmarks_on_raw_faces():
    config = StudyConfig.from_options(subjects=2, expressions=("NE", "HA"), target_vertices=3000, levels=8, lines=12,
                                      metrics=("indexed",), artifacts="raw", landmarks="auto", raw=True, cache=False)
    assert config.preprocess == PreprocessConfig.for_raw_scans(target_vertices=3000)
    r = run_study(config)
    assert len(r.infos) == 4 and not r.skipped
    from tprl.data.artifacts import Artifacts
    from tprl.data.synthetic import synthetic_population

    raw = {scan.key: scan for scan in synthetic_population(2, seed=0, artifacts=Artifacts.raw())}
    for info, mesh in zip(r.infos, r.meshes):
        truth = raw[info.key].mesh.landmark_points()
        e = np.linalg.norm(mesh.landmark_points() - truth, axis=1)
        assert e.max() < 8.0, (info.key, e)  # detected on the raw scan, then carried to a remeshed vertex


@pytest.mark.parametrize("options, message", [
    ({"landmarks": "guess"}, "landmarks must be one of given, auto"),
    ({"artifacts": "noisy"}, "artifacts must be one of raw"),
    ({"source": "frgc"}, "needs the database folder"),
    ({"source": "bu3dfe", "data_dir": "x", "artifacts": "raw"}, "artifacts are added to generated faces"),
    ({"raw": "yes"}, "raw must be true or false"),
])
def test_bad_landmark_and_raw_options(options, message):
    with pytest.raises(ValueError, match=message):
        StudyConfig.from_options(**options)


def test_empty_selection_and_no_match(tmp_path, small_result):
    with pytest.raises(TprlError, match="holds no scan"):
        path = _manifest(tmp_path, small_result)
        run_study(StudyConfig.from_options(source="manifest", manifest=str(path),
                                           **{**SMALL, "expressions": ("FE",)}))
    with pytest.raises(TprlError, match="no query has another scan"):
        run_study(StudyConfig.from_options(**{**SMALL, "expressions": ("NE",)}))


def test_a_manifest_or_selection_of_one_subject_is_refused_naming_it(tmp_path, small_result, capsys):
    path = _manifest(tmp_path, small_result)
    first = small_result.infos[0].subject
    one = tmp_path / "one.csv"
    one.write_text("\n".join(line for line in path.read_text().splitlines() if "," + first + "," in line
                             or line.startswith("mesh,")) + "\n")
    expected = (f"manifest {one}: the selection (expressions NE, HA, SU, intensity 4) holds 3 scans of only one "
                f"subject, {first!r}: verification and retrieval compare subjects with each other and need at least "
                "two; list scans of more subjects in the manifest")
    with pytest.raises(TprlError) as info:
        run_study(StudyConfig.from_options(source="manifest", manifest=str(one), expressions=("NE", "HA", "SU")))
    assert str(info.value) == expected
    out = tmp_path / "out"
    assert main(["study", "--source", "manifest", "--manifest", str(one), "--expressions", "NE,HA,SU", "--no-cache",
                 "--out", str(out)]) == 2
    assert capsys.readouterr().err == f"tprl: error: {expected}\n" and not out.exists()
    # a selection of one subject of a larger source: the same, with what to ask for instead
    with pytest.raises(TprlError, match=r"^synthetic population .*: the selection \(expressions NE, HA, intensity 4, "
                                        r"subjects 1\) holds 2 scans of only one subject, 'M0001': .*; ask for at "
                                        r"least 2 subjects$"):
        run_study(StudyConfig.from_options(subjects=1, expressions=("NE", "HA")))


@pytest.mark.parametrize("options, message", [
    ({"source": "kinect"}, "source must be one of"),
    ({"source": "manifest"}, "needs a manifest CSV"),
    ({"expressions": "NE,XX"}, "expressions must be BU-3DFE codes"),
    ({"intensity": 7}, "intensity must be 1, 2, 3 or 4"),
    ({"levels": 0}, "levels must be an integer"),
])
def test_bad_config(options, message):
    with pytest.raises(ValueError, match=message):
        StudyConfig.from_options(**options)


def test_cli_study_with_toml_config(tmp_path, capsys):
    cfg = tmp_path / "small.toml"
    cfg.write_text('[study]\nsubjects = 2\nexpressions = ["NE", "HA", "SU"]\ntarget_vertices = 3000\n'
                   'levels = 8\nlines = 12\n')
    out = tmp_path / "out"
    assert main(["study", "--config", str(cfg), "--no-baselines", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "hausdorff" in printed and "6 scans of 2 subjects" in printed
    config = json.loads((out / "config.json").read_text())
    assert config["descriptor"]["levels"] == 8 and config["baselines"] is False
    assert main(["study", "--config", str(cfg), "--intensity", "9", "--out", str(out)]) == 2


def test_two_jobs_give_the_same_numbers(small_result, tmp_path):
    # a fresh cache: the workers describe every face (their cache counts come back to the parent)
    parallel = run_study(StudyConfig.from_options(**SMALL, baselines=False, jobs=2, cache_dir=str(tmp_path / "fresh")))
    assert parallel.cache["hits"] == 0 and parallel.cache["misses"] == 3 * len(parallel.infos)
    np.testing.assert_array_equal(parallel.matrices["hausdorff"].values, small_result.matrices["hausdorff"].values)
    assert [i.key for i in parallel.infos] == [i.key for i in small_result.infos]


def test_two_jobs_run_in_two_worker_processes(tmp_path):
    data = load_source(StudyConfig.from_options(subjects=2, expressions=("NE", "HA")))
    arrived = tmp_path / "pids"
    arrived.mkdir()

    def work(data, index):
        # wait for a second process to arrive, so that one worker alone cannot take every scan;
        # if none comes within 30 s (one process only), give up once for all and let the test fail
        (arrived / f"pid-{os.getpid()}").touch()
        deadline = time.monotonic() + 30
        while len(list(arrived.glob("pid-*"))) < 2 and not (arrived / "gave-up").exists():
            if time.monotonic() > deadline:
                (arrived / "gave-up").touch()
            time.sleep(0.02)
        return os.getpid()

    infos, pids, skipped = each_scan(data, work, skip_bad=False, jobs=2, load=False)
    assert len(pids) == len(infos) == len(data) == 4 and skipped == []
    assert len(set(pids)) == 2 and os.getpid() not in pids


def test_full_protocol_uses_every_scan_of_the_subjects():
    from tprl.study import load_source

    data = load_source(StudyConfig(subjects=2, protocol="full"))
    assert len(data) == 50  # 2 subjects x (neutral + 6 expressions x 4 intensities)
    with pytest.raises(ValueError, match="protocol must be one of paper, full"):
        StudyConfig(protocol="all")
    with pytest.raises(ValueError, match="jobs must be a positive integer"):
        StudyConfig(jobs=0)


def test_cache_reuses_geodesics_and_descriptors(tmp_path):
    config = StudyConfig.from_options(**SMALL, baselines=False, cache_dir=str(tmp_path / "cache"))
    first = run_study(config)
    assert first.cache["hits"] == 0 and first.cache["writes"] > 0
    again = run_study(config)
    assert again.cache["misses"] == 0 and again.cache["hits"] == 2 * len(again.infos)  # mesh + descriptor
    np.testing.assert_array_equal(again.matrices["hausdorff"].values, first.matrices["hausdorff"].values)
    other_lines = run_study(StudyConfig.from_options(**{**SMALL, "lines": 10}, baselines=False,
                                                     cache_dir=str(tmp_path / "cache")))
    # new descriptors, but the pre-processed meshes and the potentials come from the cache
    assert other_lines.cache["hits"] == 2 * len(other_lines.infos)
    off = run_study(StudyConfig.from_options(**SMALL, baselines=False, cache=False))
    assert off.cache["hits"] == off.cache["writes"] == 0
    np.testing.assert_array_equal(off.matrices["hausdorff"].values, first.matrices["hausdorff"].values)


def test_a_rerun_on_files_reads_no_mesh_and_a_changed_file_is_recomputed(small_result, tmp_path, monkeypatch):
    import tprl.data.manifest as manifest_module

    path = _manifest(tmp_path, small_result)
    config = StudyConfig.from_options(source="manifest", manifest=str(path), baselines=False,
                                      cache_dir=str(tmp_path / "cache"), **SMALL)
    first = run_study(config)
    reads = []
    real_read = manifest_module.read_mesh
    monkeypatch.setattr(manifest_module, "read_mesh", lambda p, **kw: reads.append(p) or real_read(p, **kw))
    again = run_study(config)
    assert reads == [] and again.cache["misses"] == 0       # keyed on the files' bytes: nothing parsed
    np.testing.assert_array_equal(again.matrices["hausdorff"].values, first.matrices["hausdorff"].values)
    # a changed landmark file changes that scan's entries only (mesh, potentials, descriptor); it is read again
    lmk = tmp_path / "s1.lmk"
    mesh = small_result.meshes[1]
    moved = {n: mesh.V[int(np.argmin(np.linalg.norm(mesh.V - mesh.landmarks[n] - [6.0, 0, 0], axis=1)))]
             for n in ("right_eye_outer", "left_eye_outer", "nose_tip")}
    write_landmarks(lmk, moved)
    changed = run_study(config)
    assert [str(p) for p in reads] == [str(tmp_path / "s1.ply")]
    assert changed.cache["misses"] == 3 and changed.cache["hits"] == 2 * (len(changed.infos) - 1)
    assert not np.array_equal(changed.matrices["hausdorff"].values, first.matrices["hausdorff"].values)


def test_two_jobs_keep_order_and_report_bad_scans(small_result, tmp_path):
    path = _manifest(tmp_path, small_result, ["missing.ply,s0.lmk,X9,NE"])
    (tmp_path / "s3.lmk").write_text("nose_tip 0 0 0\n")  # a scan in the middle lacks its eye corners
    config = StudyConfig.from_options(source="manifest", manifest=str(path), skip_bad=True, baselines=False, jobs=2,
                                      cache=False, **SMALL)
    r = run_study(config)
    serial = run_study(dataclasses.replace(config, jobs=1))
    assert [i.key for i in r.infos] == [i.key for i in serial.infos] == [
        i.key for k, i in enumerate(small_result.infos) if k != 3]
    assert r.skipped == serial.skipped and len(r.skipped) == 2
    assert "missing.ply" in r.skipped[0][1]                       # listing the manifest
    assert "s3.lmk: no landmark 'right_eye_outer'" in r.skipped[1][1]   # reading its landmarks, in a worker
    np.testing.assert_array_equal(r.matrices["hausdorff"].values, serial.matrices["hausdorff"].values)


def test_study_on_a_local_dask_cluster_gives_the_same_matrices(small_result):
    r = run_study(StudyConfig.from_options(**SMALL, dask_local=2))
    for name in ("hausdorff", "baseline_mesh_icp", "indexed"):
        np.testing.assert_array_equal(r.matrices[name].values, small_result.matrices[name].values)


def test_cli_study_with_an_unreachable_scheduler_fails_fast(tmp_path, capsys):
    import socket
    import time

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.perf_counter()
    code = main(["study", "--subjects", "2", "--expressions", "NE,HA", "--target-vertices", "3000", "--levels", "8",
                 "--lines", "12", "--no-baselines", "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--cache-dir", str(tmp_path / "cache"), "--out", str(tmp_path / "out")])
    assert code == 2 and time.perf_counter() - start < 60
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_chosen_metric_describes_only_what_it_needs(small_result, tmp_path):
    r = run_study(StudyConfig.from_options(**SMALL, metrics="indexed", cache_dir=str(tmp_path / "cache")))
    assert list(r.matrices) == list(r.measures) == ["indexed"] and r.primary == "indexed"
    assert r.cache["writes"] == 3 * len(r.infos)          # mesh, potentials, one descriptor per scan
    np.testing.assert_array_equal(r.matrices["indexed"].values, small_result.matrices["indexed"].values)
    assert r.measures["indexed"] == small_result.measures["indexed"]
    written = {p.name for p in write_study(r, tmp_path / "out")}
    assert {"distances_indexed.npz", "fig3_distance_matrix.png", "fig4_retrieval.png"} <= written
    assert "(indexed)" in (tmp_path / "out" / "report.md").read_text()
    unipolar = run_study(StudyConfig.from_options(**SMALL, metrics=("baseline_unipolar", "hausdorff"), cache=False))
    assert list(unipolar.matrices) == ["baseline_unipolar", "hausdorff"] and unipolar.primary == "hausdorff"
    np.testing.assert_array_equal(unipolar.matrices["baseline_unipolar"].values,
                                  small_result.matrices["baseline_unipolar"].values)
    with pytest.raises(ValueError, match="metrics must be names from hausdorff, indexed, .* got 'icp'"):
        StudyConfig(metrics="icp")
    assert StudyConfig.from_dict(StudyConfig(metrics="indexed").to_dict()).metrics == ("indexed",)


def test_a_corrupt_cache_entry_is_recomputed_and_reported(tmp_path):
    config = StudyConfig.from_options(**SMALL, metrics="hausdorff", cache_dir=str(tmp_path / "cache"))
    first = run_study(config)
    entries = sorted((tmp_path / "cache" / "descriptor").rglob("*.npz"))
    assert len(entries) == len(first.infos)
    entries[2].write_bytes(entries[2].read_bytes()[:100])          # a truncated entry
    again = run_study(config)
    assert again.cache["corrupt"] == 1 and again.cache["writes"] == 1
    np.testing.assert_array_equal(again.matrices["hausdorff"].values, first.matrices["hausdorff"].values)
    write_study(again, tmp_path / "out", figures=False)
    assert json.loads((tmp_path / "out" / "report.json").read_text())["cache"]["corrupt"] == 1
    assert "1 corrupt entries (detected, recomputed and rewritten)" in (tmp_path / "out" / "report.md").read_text()
    assert run_study(config).cache["corrupt"] == 0                 # rewritten


def test_the_cache_line_counts_the_corrupt_pair_rows_too(tmp_path, capsys):
    from damage import flip_bytes

    argv = ["study", "--subjects", "2", "--expressions", "NE,HA,SU", "--target-vertices", "3000", "--levels", "8",
            "--lines", "12", "--metrics", "hausdorff", "--cache-dir", str(tmp_path / "cache")]
    assert main([*argv, "--out", str(tmp_path / "first")]) == 0
    capsys.readouterr()
    rows = sorted((tmp_path / "cache" / "pairs").rglob("*.npz"))
    for path in [*rows, sorted((tmp_path / "cache" / "descriptor").rglob("*.npz"))[0]]:
        flip_bytes(path)
    assert main([*argv, "--out", str(tmp_path / "again")]) == 0
    report = json.loads((tmp_path / "again" / "report.json").read_text())
    scans, pairs = report["cache"], report["pairs"]["entries"]
    assert scans["corrupt"] == 1 and pairs["corrupt"] >= 1           # report.json counted the rows already
    total = {k: scans[k] + pairs[k] for k in scans}
    assert report["cache_totals"] == total
    line = (f"cache (scans, pairs): {total['hits']} hits, {total['misses']} misses, {total['corrupt']} corrupt entries "
            f"recomputed, {total['writes']} writes, {total['write_errors']} write errors")
    assert capsys.readouterr().out.splitlines()[-1] == line
    md = (tmp_path / "again" / "report.md").read_text()
    assert f"Cache, every stage (scans, pairs): {line.split(': ', 1)[1]}." in md
    assert f"row entries: {pairs['hits']} read, {pairs['corrupt']} corrupt (recomputed)" in md


# ------------------------------------------------------------------ distance pairs in the cache

#: Every way a study computes distance pairs: ICP tiles, elastic curves, weighted Kabsch (cells of
#: indexed_weighted, uniform for the fusion's indexed component), and the vectorized indexed matrix.
#: The fusion comes before indexed and indexed_weighted, so it makes its own indexed component.
PAIRS = dict(expressions=("NE", "HA"), target_vertices=2000, levels=6, lines=10,
             metrics=("hausdorff", "elastic_radial", "fusion", "indexed_weighted", "indexed"),
             fusion="indexed,elastic_levels,elastic_radial")
#: The metrics whose pairs are cached, each as many times as it computes the matrix's pairs.
CACHED = {"hausdorff": 1, "elastic_radial": 1, "indexed_weighted": 1, "fusion": 2}   # fusion: 2 components


def count_pairs(monkeypatch) -> list:
    """Record the pairs of every call of the functions that compute distance pairs, as (function, pairs)."""
    import tprl.matching
    import tprl.study

    calls = []

    def counting(module, name):
        real = getattr(module, name)

        def wrapper(*args, pairs=None, **kwargs):
            calls.append((name, None if pairs is None else sorted(zip(*(np.asarray(p).tolist() for p in pairs)))))
            return real(*args, pairs=pairs, **kwargs)

        monkeypatch.setattr(module, name, wrapper)

    for name in ("pairwise_matrix", "cross_matrix", "curve_distances", "weighted_indexed"):
        counting(tprl.study, name)
    for name in ("curve_distances", "weighted_indexed"):   # what match_matrix would compute itself
        counting(tprl.matching, name)
    return calls


def copied_cache(cold, tmp_path):
    import shutil

    return str(shutil.copytree(cold[1], tmp_path / "cache"))


@pytest.fixture(scope="module")
def cold_pairs(tmp_path_factory):
    """A study of 2 subjects (4 scans) with a fresh cache, and that cache's folder."""
    folder = tmp_path_factory.mktemp("pair-cache")
    return run_study(StudyConfig.from_options(subjects=2, **PAIRS, cache_dir=str(folder))), folder


def test_a_cold_study_computes_every_pair_once(cold_pairs):
    r = cold_pairs[0]
    n = len(r.infos) * (len(r.infos) - 1) // 2
    assert r.pairs["metrics"] == {"indexed": {"cached": 0, "computed": n},
                                  **{m: {"cached": 0, "computed": k * n} for m, k in CACHED.items()}}
    entries = r.pairs["entries"]
    assert entries["hits"] == 0 and entries["writes"] == 5 * (len(r.infos) - 1)   # a row per scan but the last


def test_a_rerun_computes_no_pair_and_gives_identical_matrices(cold_pairs, tmp_path, monkeypatch):
    cold, folder = cold_pairs
    calls = count_pairs(monkeypatch)
    again = run_study(StudyConfig.from_options(subjects=2, **PAIRS, cache_dir=str(folder)))
    assert calls == []
    n = len(again.infos) * (len(again.infos) - 1) // 2
    assert again.pairs["metrics"] == {"indexed": {"cached": 0, "computed": n},    # vectorized, recomputed
                                      **{m: {"cached": k * n, "computed": 0} for m, k in CACHED.items()}}
    assert again.pairs["entries"]["hits"] == 5 * (len(again.infos) - 1) and again.pairs["entries"]["writes"] == 0
    for name, matrix in cold.matrices.items():
        assert matrix.values.tobytes() == again.matrices[name].values.tobytes(), name
    write_study(again, tmp_path / "out", figures=False)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["pairs"]["metrics"]["hausdorff"] == {"cached": n, "computed": 0}
    assert f"Distance pairs: {5 * n} read from the cache, {n} computed" in (tmp_path / "out" / "report.md").read_text()


def test_a_study_on_more_scans_computes_exactly_the_new_pairs(cold_pairs, tmp_path, monkeypatch):
    cold, _ = cold_pairs
    calls = count_pairs(monkeypatch)
    more = run_study(StudyConfig.from_options(subjects=3, **PAIRS, cache_dir=copied_cache(cold_pairs, tmp_path)))
    monkeypatch.undo()
    n_old, n = len(cold.infos), len(more.infos)
    assert [i.key for i in more.infos[:n_old]] == [i.key for i in cold.infos]     # the new subject comes after
    new_pairs = (n - n_old) * n_old + (n - n_old) * (n - n_old - 1) // 2
    old_pairs = n_old * (n_old - 1) // 2
    for name, k in CACHED.items():
        assert more.pairs["metrics"][name] == {"cached": k * old_pairs, "computed": k * new_pairs}, name
    # the functions that compute pairs were given exactly the pairs with a new scan, once per matrix
    assert all(pairs is not None for _, pairs in calls)
    computed = [p for _, pairs in calls for p in pairs]
    assert len(computed) == sum(CACHED.values()) * new_pairs and all(j >= n_old for _, j in computed)
    fresh = run_study(StudyConfig.from_options(subjects=3, **PAIRS, cache=False))
    for name, matrix in fresh.matrices.items():
        assert matrix.values.tobytes() == more.matrices[name].values.tobytes(), name


def test_a_corrupt_pair_entry_is_detected_removed_and_recomputed(cold_pairs, tmp_path):
    from tprl.cache import Cache

    cold, _ = cold_pairs
    config = StudyConfig.from_options(subjects=2, **PAIRS, cache_dir=copied_cache(cold_pairs, tmp_path))
    entry = sorted((tmp_path / "cache" / "pairs").rglob("*.npz"))[0]
    held = len(Cache(tmp_path / "cache").get_pairs(entry.stem)[0])
    entry.write_bytes(entry.read_bytes()[:200])                      # a truncated row
    again = run_study(config)
    assert again.pairs["entries"]["corrupt"] == 1 and again.pairs["entries"]["writes"] == 1
    assert sum(c["computed"] for name, c in again.pairs["metrics"].items() if name != "indexed") == held
    for name, matrix in cold.matrices.items():
        assert matrix.values.tobytes() == again.matrices[name].values.tobytes(), name
    assert Cache(tmp_path / "cache").verify().healthy                 # rewritten whole
    third = run_study(config)
    assert third.pairs["entries"]["corrupt"] == 0
    assert all(c["computed"] == 0 for name, c in third.pairs["metrics"].items() if name != "indexed")


def test_other_weights_or_trim_compute_no_elastic_pair_but_the_weighted_cells_again(cold_pairs, tmp_path):
    from tprl.matching import MatchConfig, match_matrix

    cold, _ = cold_pairs
    r = run_study(StudyConfig.from_options(subjects=2, **PAIRS, curve_trim=0.1, weights="upper",
                                           cache_dir=copied_cache(cold_pairs, tmp_path)))
    n = len(r.infos) * (len(r.infos) - 1) // 2
    assert r.pairs["metrics"]["elastic_radial"] == {"cached": n, "computed": 0}     # weights apply after
    assert r.pairs["metrics"]["indexed_weighted"] == {"cached": 0, "computed": n}   # their cells are in the key
    assert r.pairs["metrics"]["fusion"] == {"cached": 2 * n, "computed": 0}         # uniform indexed, levels
    expected = match_matrix("elastic_radial", r.descriptors, config=MatchConfig(trim=0.1), weights="upper")
    assert r.matrices["elastic_radial"].values.tobytes() == expected.tobytes()
    assert not np.array_equal(r.matrices["indexed_weighted"].values, cold.matrices["indexed_weighted"].values)


def test_identification_pairs_are_cached_and_a_distractor_adds_its_row(tmp_path):
    ident = dict(subjects=2, expressions=("NE", "HA"), intensity=4, target_vertices=2000, levels=6, lines=10,
                 protocol="identification", metrics=("hausdorff",), bootstrap_resamples=50)
    config = StudyConfig.from_options(**ident, cache_dir=str(tmp_path / "cache"))
    first = run_study(config)
    assert first.pairs["metrics"]["hausdorff"] == {"cached": 0, "computed": 4}     # 2 gallery x 2 probes
    again = run_study(config)
    assert again.pairs["metrics"]["hausdorff"] == {"cached": 4, "computed": 0}
    assert again.matrices["hausdorff"].values.tobytes() == first.matrices["hausdorff"].values.tobytes()
    wider = run_study(dataclasses.replace(config, distractors=1))
    assert wider.matrices["hausdorff"].values.shape == (3, 2)
    assert wider.pairs["metrics"]["hausdorff"] == {"cached": 4, "computed": 2}     # the distractor's row
    fresh = run_study(dataclasses.replace(config, distractors=1, cache=False))
    assert fresh.pairs == {"metrics": {"hausdorff": {"cached": 0, "computed": 6}}, "entries": None}
    assert wider.matrices["hausdorff"].values.tobytes() == fresh.matrices["hausdorff"].values.tobytes()


# ------------------------------------------------------------------ the identification protocol

IDENT = dict(subjects=3, expressions=("NE", "HA", "SU"), intensity=(2, 4), target_vertices=3000, levels=8, lines=12,
             protocol="identification", metrics=("hausdorff", "indexed", "baseline_mesh_icp", "baseline_region_icp",
                                                 "hausdorff_normalized"),
             bootstrap_resamples=200)


@pytest.fixture(scope="module")
def ident_result():
    return run_study(StudyConfig.from_options(**IDENT, distractors=1))


def test_identification_gallery_and_probes(ident_result):
    r = ident_result
    gallery = [r.infos[i] for i in r.split.gallery]
    probes = [r.infos[j] for j in r.split.probes]
    assert [g.expression for g in gallery] == ["NE"] * 4          # 3 subjects + 1 distractor, one neutral each
    assert len({g.subject for g in gallery}) == 4
    assert len(probes) == 3 * 2 * 2                                # 3 subjects x (HA, SU) x intensities 2, 4
    assert {p.intensity for p in probes} == {2, 4} and all(p.expression != "NE" for p in probes)
    distractor = (set(g.subject for g in gallery) - set(p.subject for p in probes)).pop()
    assert sum(i.subject == distractor for i in r.infos) == 1      # only its neutral scan was described
    for name, matrix in r.matrices.items():
        assert matrix.values.shape == (4, 12)
        assert matrix.labels == tuple(g.key for g in gallery) and matrix.column_labels == tuple(p.key for p in probes)


def test_identification_matrix_entries_are_the_pairs_distances(ident_result):
    from tprl.distances import METRICS

    r = ident_result
    g, p = r.split.gallery[1], r.split.probes[5]
    D = r.matrices["hausdorff"].values
    assert D[1, 5] == METRICS["hausdorff"](r.descriptors[g], r.descriptors[p])
    assert np.isclose(r.matrices["indexed"].values[1, 5], METRICS["indexed"](r.descriptors[g], r.descriptors[p]))


def test_identification_measures_and_report(ident_result, tmp_path):
    r = ident_result
    assert set(r.measures) == set(IDENT["metrics"])
    assert 0 < r.matrices["hausdorff_normalized"].values.max() <= 1
    for name, m in r.measures.items():
        assert m["n_probes"] == 12 and m["n_gallery"] == 4 and m["open_set_misses"] == 0
        assert m["rank1_ci"][0] <= m["rank1"] <= m["rank1_ci"][1]
        assert set(m["per_expression"]) == {"HA", "SU"} and set(m["per_intensity"]) == {"2", "4"}
        assert len(m["cmc"]) == 20 and m["cmc"][-1] == 1.0          # 4 gallery subjects: rank 4 finds everyone
    written = {p.name for p in write_study(r, tmp_path / "out")}
    assert {"cmc.png", "roc.png", "det.png", "rank1_breakdown.png", "report.json", "report.md",
            "distances_hausdorff.csv"} <= written and "fig4_retrieval.png" not in written
    report = json.loads((tmp_path / "out" / "report.json").read_text(), parse_constant=pytest.fail)  # no NaN
    assert len(report["gallery"]) == 4 and len(report["probes"]) == 12
    # 12 probes x 3 other gallery subjects: 36 impostor comparisons, too few for any of the three FARs
    for m in report["metrics"].values():
        assert (m["n_genuine_comparisons"], m["n_impostor_comparisons"]) == (12, 36)
        assert all(m[k] is None and m[k + "_ci"] is None for k in ("vr_far_0.0001", "vr_far_0.001", "vr_far_0.01"))
    text = (tmp_path / "out" / "report.md").read_text()
    assert ("| metric | rank-1 [95% CI] | VR@0.01%FAR [95% CI] | VR@0.1%FAR [95% CI] | VR@1%FAR [95% CI] | "
            "EER [95% CI] | AUC |") in text
    assert "| n/a | n/a | n/a |" in text and "12 genuine and 36 impostor comparisons" in text
    assert ("n/a in VR@0.01%FAR: fewer than 10,000 impostor comparisons (1/FAR), so the VR at that FAR is not "
            "measurable (these probes have 36).") in text
    assert "n/a in VR@1%FAR: fewer than 100 impostor comparisons" in text
    from tprl.distances import load_distance_matrix

    back = load_distance_matrix(tmp_path / "out" / "distances_indexed.npz")
    assert back.column_labels == r.matrices["indexed"].column_labels
    np.testing.assert_array_equal(back.values, r.matrices["indexed"].values)


def test_recognition_table_gives_every_far_its_own_interval():
    from tprl.evaluation import recognition_measures
    from tprl.study import RECOGNITION_COLUMNS, format_interval, recognition_table

    rng = np.random.default_rng(0)
    g = np.arange(11)
    p = np.repeat(g, 10)  # 110 probes x 10 impostor subjects: 1,100 impostor comparisons, enough for 0.1% and 1%
    D = rng.normal(size=(11, 110)) + 2.0 * (g[:, None] != p[None, :])
    m = recognition_measures(D, g, p, n_resamples=100).to_dict()
    assert [name for name, _, _ in RECOGNITION_COLUMNS] == ["rank-1", "VR@0.01%FAR", "VR@0.1%FAR", "VR@1%FAR", "EER"]
    lines = recognition_table({"a": m})
    cells = [c.strip() for c in lines[2].split("|")[1:-1]]
    assert cells == ["a", format_interval(m, "rank1", "rank1_ci"), "n/a",
                     f"{m['vr_far_0.001']:.3f} [{m['vr_far_0.001_ci'][0]:.3f}, {m['vr_far_0.001_ci'][1]:.3f}]",
                     f"{m['vr_far_0.01']:.3f} [{m['vr_far_0.01_ci'][0]:.3f}, {m['vr_far_0.01_ci'][1]:.3f}]",
                     format_interval(m, "eer", "eer_ci"), f"{m['auc']:.3f}"]
    assert m["vr_ci"] == m["vr_far_0.001_ci"] != m["vr_far_0.01_ci"]
    assert lines[3:] == ["", "- n/a in VR@0.01%FAR: fewer than 10,000 impostor comparisons (1/FAR), so the VR at that "
                             "FAR is not measurable (these probes have 1,100)."]


def test_identification_split_fallbacks():
    from tprl.data.scan import ScanInfo
    from tprl.study import identification_split

    infos = [ScanInfo("a", "NE", 0, "x"), ScanInfo("a", "HA", 4, "x"), ScanInfo("b", "SU", 2, "x"),
             ScanInfo("b", "HA", 2, "x"), ScanInfo("c", "NE", 0, "x")]
    first = identification_split(infos, probe_subjects={"a", "b"})
    assert first.gallery == (0, 2, 4) and first.probes == (1, 3) and "b_SU02" in first.notes[0]
    skip = identification_split(infos, probe_subjects={"a", "b"}, fallback="skip")
    assert skip.gallery == (0, 4) and skip.probes == (1, 2, 3) and "open-set" in skip.notes[0]
    with pytest.raises(TprlError, match="subject b has no neutral scan"):
        identification_split(infos, fallback="error")
    with pytest.raises(TprlError, match="no probe"):
        identification_split([infos[0], infos[4]])


def test_identification_open_set_probe_is_counted():
    from tprl.evaluation import recognition_measures

    D = np.array([[1.0, 5.0], [5.0, 1.0]])
    m = recognition_measures(D, ["a", "b"], ["a", "z"], n_resamples=50).to_dict()
    assert m["open_set_misses"] == 1 and m["rank1"] == 0.5


@pytest.mark.parametrize("options, message", [
    (dict(intensity=5), "intensity must be 1, 2, 3 or 4"),
    (dict(intensity="2,x"), "comma-separated"),
    (dict(distractors=2), "distractors are for the identification protocol"),
    (dict(protocol="identification", gallery_fallback="maybe"), "gallery_fallback must be one of"),
    (dict(protocol="identification", bootstrap_resamples=0), "bootstrap_resamples must be a positive"),
])
def test_identification_bad_options(options, message):
    with pytest.raises(ValueError, match=message):
        StudyConfig(**options)


def test_intensity_list_round_trips():
    c = StudyConfig(protocol="identification", intensity="4,2")
    assert c.intensity == (2, 4) and c.intensities == (2, 4)
    assert StudyConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert StudyConfig(intensity=[3]).intensity == 3


def test_identification_with_no_probe_is_a_clear_error(tmp_path, capsys):
    code = main(["study", "--protocol", "identification", "--subjects", "2", "--expressions", "NE",
                 "--target-vertices", "2000", "--levels", "6", "--lines", "8", "--metrics", "indexed",
                 "--out", str(tmp_path / "out")])
    assert code == 2 and "no probe" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ one config tree: flat keys, nested tables, flags

def test_flat_options_are_routed_to_the_nested_configs():
    from tprl.descriptor import DescriptorConfig
    from tprl.matching import MatchConfig

    c = StudyConfig.from_options(subjects=2, levels=8, alpha=100.0, target_vertices=3000, remesh_iterations=3,
                                 curve_trim=0.1, curve_combine="median", elastic_rotation=True, fusion="indexed")
    assert c.subjects == 2
    assert c.descriptor == DescriptorConfig(levels=8, alpha=100.0)
    assert c.preprocess == PreprocessConfig(target_vertices=3000, remesh_iterations=3)
    assert c.match == MatchConfig(trim=0.1, combine="median", rotation=True, fusion=("indexed",))
    # raw: the raw-scan preset, the other pre-processing options laid over it
    raw = StudyConfig.from_options(raw=True, target_vertices=3000, close_holes_diameter=30.0)
    assert raw.preprocess == PreprocessConfig.for_raw_scans(target_vertices=3000, close_holes_diameter=30.0)
    assert StudyConfig.from_options(raw=False) == StudyConfig()
    # a nested table says the same as flat keys
    nested = StudyConfig.from_dict({"subjects": 2, "descriptor": {"levels": 8, "alpha": 100.0},
                                    "preprocess": {"target_vertices": 3000, "remesh_iterations": 3},
                                    "match": {"trim": 0.1, "combine": "median", "rotation": True,
                                              "fusion": ["indexed"]}})
    assert nested == c


def test_the_defaults_live_in_the_nested_configs():
    from tprl.descriptor import DescriptorConfig
    from tprl.matching import MatchConfig

    c = StudyConfig()
    assert (c.preprocess, c.descriptor, c.match) == (PreprocessConfig(), DescriptorConfig(), MatchConfig())
    assert (c.preprocess.target_vertices, c.preprocess.remesh_iterations) == (8000, 5)


def test_to_dict_is_nested_and_round_trips():
    c = StudyConfig.from_options(protocol="identification", intensity="2,4", raw=True, target_vertices=3000,
                                 levels=8, reference="nose_tip", fusion_weights="1,2,1", metrics="indexed,fusion")
    d = json.loads(json.dumps(c.to_dict()))
    assert d["descriptor"]["levels"] == 8 and d["preprocess"]["remove_spikes"] == 6.0
    assert d["match"]["fusion_weights"] == [1.0, 2.0, 1.0] and "levels" not in d and "raw" not in d
    assert StudyConfig.from_dict(d) == c
    # a flat config of before (report.json of an earlier version) still reads
    old = {"subjects": 2, "levels": 8, "target_vertices": 3000, "remesh_iterations": 5, "raw": False,
           "curve_combine": "trimmed", "curve_trim": 0.2, "curve_quality": 0.5, "elastic_rotation": False,
           "fusion": ["indexed_weighted", "elastic_radial", "elastic_levels"], "fusion_weights": None}
    assert StudyConfig.from_dict(old) == StudyConfig.from_options(subjects=2, levels=8, target_vertices=3000)


@pytest.mark.parametrize("options, error, message", [
    ({"levles": 3}, ValueError, r"unknown study option 'levles' \(known: .*curve_trim.*levels.*raw.*"),
    ({"descriptor": {"levles": 3}}, ValueError, r"unknown study option descriptor.levles \(known in descriptor: "),
    ({"match": {"curve_trim": 0.1}}, ValueError, r"unknown study option match.curve_trim .*trim"),
    ({"levels": 8, "descriptor": {"levels": 10}}, ValueError, "'levels' is given twice"),
    ({"descriptor": 8}, ValueError, "'descriptor' must be a table of its options"),
    ({"raw": "yes"}, ValueError, "raw must be true or false"),
    ({"target_vertices": 50}, ValueError, "target_vertices must be at least 100"),
    ({"target_vertices": 3000, "target_edge_length": 1.0}, ValueError, "at most one of target_vertices"),
])
def test_bad_flat_options(options, error, message):
    with pytest.raises(error, match=message):
        StudyConfig.from_options(**options)


def test_the_constructor_takes_configs_not_flat_options():
    with pytest.raises(TypeError, match="descriptor must be a DescriptorConfig.*from_options"):
        StudyConfig(descriptor={"levels": 8})
    with pytest.raises(TypeError, match="levels"):
        StudyConfig(levels=8)


#: Every flag of tprl study before the config tree, with a value: each still parses to the same option.
OLD_STUDY_FLAGS = ["--source", "synthetic", "--subjects", "3", "--expressions", "NE,HA", "--intensity", "2", "--seed",
              "1", "--geodesic", "dijkstra", "--levels", "8", "--lines", "12", "--extract", "band", "--alpha", "100",
              "--target-vertices", "3000", "--skip-bad", "--landmarks", "auto", "--raw", "--artifacts", "raw",
              "--no-baselines", "--metrics", "indexed,fusion", "--protocol", "identification", "--distractors", "1",
              "--gallery-fallback", "skip", "--jobs", "2", "--weights", "upper", "--curve-combine", "median",
              "--curve-trim", "0.1", "--curve-quality", "0.3", "--elastic-rotation", "--fusion", "indexed",
              "--fusion-weights", "1", "--dask-local", "2", "--cache-dir", "C", "--no-cache", "--out", "x"]


def test_every_flag_of_before_still_works_and_names_its_option():
    from tprl.cli import build_parser
    from tprl.cli.options import study_options

    parser = build_parser()
    c = StudyConfig.from_options(**study_options(parser.parse_args(["study", *OLD_STUDY_FLAGS]), {}))
    assert (c.subjects, c.expressions, c.intensity, c.seed, c.landmarks, c.artifacts, c.skip_bad) == (
        3, ("NE", "HA"), 2, 1, "auto", "raw", True)
    assert (c.descriptor.geodesic, c.descriptor.levels, c.descriptor.lines, c.descriptor.extract,
            c.descriptor.alpha) == ("dijkstra", 8, 12, "band", 100.0)
    assert c.preprocess == PreprocessConfig.for_raw_scans(target_vertices=3000)
    assert (c.baselines, c.metrics, c.protocol, c.distractors, c.gallery_fallback, c.jobs) == (
        False, ("indexed", "fusion"), "identification", 1, "skip", 2)
    assert (c.weights, c.match.combine, c.match.trim, c.match.quality, c.match.rotation, c.match.fusion,
            c.match.fusion_weights) == ("upper", "median", 0.1, 0.3, True, ("indexed",), (1.0,))
    assert (c.dask_local, c.cache_dir, c.cache) == (2, "C", False)
    # the other commands' study flags
    face = OLD_STUDY_FLAGS[:OLD_STUDY_FLAGS.index("--no-baselines")] + ["--out", "x"]
    match = OLD_STUDY_FLAGS[OLD_STUDY_FLAGS.index("--weights"):OLD_STUDY_FLAGS.index("--dask-local")]
    for command, extra in (("fit-weights", ["--protocol", "full", "--jobs", "2", *match, "--cache-dir", "C",
                                            "--no-cache"]),
                           ("ablate", match), ("robustness", [])):
        options = study_options(parser.parse_args([command, *face, *extra]), {})
        assert options["levels"] == 8 and options["raw"] is True, command
    benchmark = parser.parse_args(["benchmark", "--config", "s.toml", "--subjects", "2", "--data-dir", "D",
                                   "--jobs", "2", "--scheduler", "tcp://h:1", "--skip-bad", "--cache-dir", "C",
                                   "--no-cache", "--weights", "upper", "--out", "x"])
    assert study_options(benchmark) == {"subjects": 2, "data_dir": "D", "jobs": 2, "scheduler": "tcp://h:1",
                                        "skip_bad": True, "cache_dir": "C", "cache": False, "weights": "upper"}


def test_flags_override_a_nested_toml_table(tmp_path):
    from tprl.cli import build_parser
    from tprl.cli.options import read_toml, study_options

    cfg = tmp_path / "c.toml"
    cfg.write_text("[study]\nsubjects = 2\nraw = true\n[study.descriptor]\nlevels = 8\nlines = 12\n"
                   "[study.preprocess]\ntarget_vertices = 3000\n")
    args = build_parser().parse_args(["study", "--config", str(cfg), "--levels", "10", "--out", "x"])
    c = StudyConfig.from_options(**study_options(args, read_toml(args.config, "study")))
    assert (c.subjects, c.descriptor.levels, c.descriptor.lines) == (2, 10, 12)
    assert c.preprocess == PreprocessConfig.for_raw_scans(target_vertices=3000)


def test_every_option_has_help_and_a_flag_that_parses():
    import argparse

    from tprl.cli.options import add_option_flags
    from tprl.study import STUDY_OPTIONS

    assert all(o.help for o in STUDY_OPTIONS.values()), [k for k, o in STUDY_OPTIONS.items() if not o.help]
    p = argparse.ArgumentParser()
    add_option_flags(p, STUDY_OPTIONS, STUDY_OPTIONS)  # every option can be a flag: no clash, help formats
    assert "--no-remesh" in p.format_help() and "--elastic-seed-window" in p.format_help()
    args = p.parse_args(["--remesh-iterations", "3", "--eps", "1.5", "--reference", "nose_tip", "--no-remesh"])
    c = StudyConfig.from_options(**{k: v for k, v in vars(args).items() if v is not None})
    assert c.preprocess == PreprocessConfig(remesh=False, remesh_iterations=3)
    assert (c.descriptor.eps, c.descriptor.reference) == (1.5, ("nose_tip",))
