"""The content-keyed cache: keys, round trips, corrupt entries, full disks, info/clear and the CLI."""

from __future__ import annotations

import argparse
import dataclasses
import errno
import io
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from damage import flip_bytes, truncate

from tprl import cache as cache_module
from tprl import surfaces
from tprl.cache import (
    CACHE_FORMAT,
    STAGES,
    Cache,
    CacheStats,
    NullCache,
    code_fingerprint,
    default_cache_dir,
    descriptor_key,
    file_key,
    key,
    mesh_key,
    open_cache,
    potentials_key,
    preprocess_key,
)
from tprl.cli.cache import add_commands as add_cache_command
from tprl.descriptor import DescriptorConfig, describe_stages, descriptor_from_stages
from tprl.mesh import FaceMesh
from tprl.preprocess import PreprocessConfig

REFERENCES = {"right_eye_outer": [-20.0, 15.0, 0.0], "left_eye_outer": [20.0, 15.0, 0.0],
              "nose_tip": [0.0, -10.0, 0.0]}


@pytest.fixture(scope="module")
def face():
    V, F = surfaces.flat_disk(50.0, n_vertices=1200, seed=3)
    return FaceMesh(V, F, REFERENCES, name="flat disk")


@pytest.fixture(scope="module")
def described(face):
    """Potentials and a real descriptor of the face (small K and M, for speed)."""
    stages = describe_stages(face, DescriptorConfig(levels=5, lines=8))
    return stages.potentials, descriptor_from_stages(stages)


@pytest.fixture
def cache(tmp_path):
    return Cache(tmp_path / "cache")


def entries(root: Path):
    return sorted(p for p in root.rglob("*") if p.is_file())


def run(argv):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    add_cache_command(sub)
    args = parser.parse_args(argv)
    return args.run(args)


# ------------------------------------------------------------------ keys


def test_keys_are_stable_across_calls_copies_and_memory_layout(face):
    k = mesh_key(face)
    assert k == mesh_key(face)
    assert len(k) == 64 and int(k, 16) >= 0
    copy = FaceMesh(np.asfortranarray(face.V.copy()), face.F.copy(),
                    dict(reversed(list(face.landmarks.items()))), name="another name")
    assert mesh_key(copy) == k  # content only: not the name, the landmark order or the layout
    assert key({"a": 1, "b": [1.5, "x"]}) == key({"b": [1.5, "x"], "a": 1})
    config = PreprocessConfig(target_vertices=1000)
    assert preprocess_key(k, config) == preprocess_key(k, PreprocessConfig(target_vertices=1000))


def test_keys_tell_types_and_values_apart():
    a = np.arange(6, dtype=np.float64)
    distinct = [key(a), key(a.astype(np.float32)), key(a.reshape(2, 3)), key(a.astype(np.int64)),
                key("1"), key(1), key(1.0), key(True), key(None), key(b"1"), key(["a", "b"]), key(["ab"]),
                key("a", "b"), key(("a", "b"))]
    assert len(set(distinct)) == len(distinct) - 1  # key("a", "b") == key(("a", "b")): both are the parts tuple
    with pytest.raises(TypeError, match="object array"):
        key(np.array([object()]))
    with pytest.raises(TypeError, match="cannot key a set"):
        key({1, 2})


def test_keys_include_the_version_and_cache_format(monkeypatch):
    before = key("x")
    monkeypatch.setattr(cache_module, "__version__", "999.0")
    assert key("x") != before
    monkeypatch.undo()
    monkeypatch.setattr(cache_module, "CACHE_FORMAT", CACHE_FORMAT + 1)
    assert key("x") != before


def test_a_changed_code_fingerprint_is_a_miss_and_the_same_one_a_hit(cache, face, monkeypatch):
    pconfig = PreprocessConfig()
    monkeypatch.setattr(cache_module, "code_fingerprint", lambda: "a" * 64)
    pre = preprocess_key(mesh_key(face), pconfig)
    cache.put_mesh(pre, face)
    monkeypatch.setattr(cache_module, "code_fingerprint", lambda: "b" * 64)  # an edited algorithm, a new libigl
    changed = preprocess_key(mesh_key(face), pconfig)
    assert changed != pre
    calls = []
    assert cache.get_or_compute("preprocess", changed, lambda: calls.append(1) or face) is face
    assert calls == [1] and cache.stats.hits == 0 and cache.stats.misses == 1
    monkeypatch.setattr(cache_module, "code_fingerprint", lambda: "a" * 64)  # back to the code that wrote it
    assert preprocess_key(mesh_key(face), pconfig) == pre
    assert cache.get_mesh(pre).V.tobytes() == face.V.tobytes() and cache.stats.hits == 1


def test_the_fingerprint_follows_the_package_source_and_the_library_versions(tmp_path):
    package = tmp_path / "tprl"
    (package / "cli").mkdir(parents=True)
    (package / "data").mkdir()
    (package / "geodesics.py").write_text("STEP = 1\n")
    (package / "data" / "synthetic.py").write_text("SEED = 0\n")
    (package / "cli" / "face.py").write_text("HELP = 'a'\n")
    (package / "notes.txt").write_text("not code")
    versions = {"python": "3.12", "numpy": "numpy 2.0.0", "igl": "libigl 2.6.1", "open3d": "absent"}
    fingerprint = cache_module._fingerprint(package, versions)
    assert len(fingerprint) == 64
    (package / "cli" / "face.py").write_text("HELP = 'b'\n")
    (package / "notes.txt").write_text("changed")
    assert cache_module._fingerprint(package, versions) == fingerprint  # the command line and other files: no
    (package / "data" / "synthetic.py").write_text("SEED = 1\n")
    assert cache_module._fingerprint(package, versions) != fingerprint
    (package / "data" / "synthetic.py").write_text("SEED = 0\n")
    assert cache_module._fingerprint(package, versions) == fingerprint
    (package / "data" / "synthetic.py").rename(package / "data" / "generated.py")  # same bytes, other module
    assert cache_module._fingerprint(package, versions) != fingerprint
    (package / "data" / "generated.py").rename(package / "data" / "synthetic.py")
    for change in ({"igl": "libigl 2.6.2"}, {"open3d": "open3d-cpu 0.19.0"}, {"python": "3.13"}):
        assert cache_module._fingerprint(package, {**versions, **change}) != fingerprint, change


def test_the_fingerprint_reads_library_versions_without_importing_them():
    program = ("import json, sys; import tprl.cache as c; fp = c.code_fingerprint(); "
               "print(json.dumps([fp, c._dependency_versions(), 'pymeshlab' in sys.modules, 'open3d' in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, check=True).stdout
    fingerprint, versions, pymeshlab_imported, open3d_imported = json.loads(out)
    assert fingerprint == code_fingerprint()  # the same code in another process: the same fingerprint
    assert versions["numpy"] == f"numpy {np.__version__}"
    assert versions["scipy"].startswith("scipy ") and versions["igl"].startswith("libigl ")
    assert versions["python"] == f"{sys.version_info.major}.{sys.version_info.minor}"
    assert set(versions) == {"python", "numpy", "scipy", "igl", "pymeshlab", "open3d"}
    assert not pymeshlab_imported and not open3d_imported


def test_description_options_change_the_descriptor_key_but_not_the_potentials_key(face):
    pre = preprocess_key(mesh_key(face), PreprocessConfig())
    base = DescriptorConfig()

    def pot(c):
        return potentials_key(pre, c.geodesic, c.heat_time_factor, c.reference)

    for change in ({"lines": 72}, {"levels": 10}, {"extract": "band"}, {"alpha": "max"}, {"alpha": 40.0},
                   {"representation": "levels"}, {"eps": 1.5}):
        other = dataclasses.replace(base, **change)
        assert descriptor_key(pre, other) != descriptor_key(pre, base), change
        assert pot(other) == pot(base), change
    for change in ({"geodesic": "dijkstra"}, {"heat_time_factor": 2.0}, {"reference": ("nose_tip",)}):
        other = dataclasses.replace(base, **change)
        assert pot(other) != pot(base), change
        assert descriptor_key(pre, other) != descriptor_key(pre, base), change
    # the heat time factor does not matter to the other methods
    assert potentials_key(pre, "dijkstra", 1.0, base.reference) == potentials_key(pre, "dijkstra", 3.0, base.reference)


def test_changing_the_input_changes_every_key(face, tmp_path):
    V = face.V.copy()
    V[7, 2] += 1e-9
    moved = FaceMesh(V, face.F, face.landmarks)
    relabelled = face.with_landmarks({"nose_tip": [0.0, -10.0, 1e-6]})
    pconfig, dconfig = PreprocessConfig(), DescriptorConfig()

    def all_keys(mk):
        pre = preprocess_key(mk, pconfig)
        return {pre, potentials_key(pre, dconfig.geodesic, dconfig.heat_time_factor, dconfig.reference),
                descriptor_key(pre, dconfig)}

    original = all_keys(mesh_key(face))
    assert not original & all_keys(mesh_key(moved))
    assert not original & all_keys(mesh_key(relabelled))
    assert preprocess_key(mesh_key(face), PreprocessConfig(close_holes=10)) not in original
    a, b = tmp_path / "a.obj", tmp_path / "b.obj"
    a.write_bytes(b"v 0 0 0\n")
    b.write_bytes(b"v 0 0 1\n")
    assert file_key(a) != file_key(b)
    b.write_bytes(b"v 0 0 0\n")
    assert file_key(a) == file_key(b)


def test_key_helpers_reject_bad_arguments(face):
    with pytest.raises(TypeError, match="FaceMesh"):
        mesh_key(face.V)
    with pytest.raises(ValueError, match="mesh_key must be a 64-character hex key"):
        preprocess_key("abc", PreprocessConfig())
    with pytest.raises(TypeError, match="config dataclass"):
        descriptor_key("0" * 64, {"lines": 36})
    with pytest.raises(ValueError, match="reference_names"):
        potentials_key("0" * 64, "heat", 1.0, [])


# ------------------------------------------------------------------ round trips, hits and misses


def test_each_payload_round_trips_bit_identically(cache, face, described):
    U, descriptor = described
    k = key("round trip")
    assert cache.put_mesh(k, face)
    mesh = cache.get_mesh(k)
    assert mesh.V.tobytes() == face.V.tobytes() and mesh.V.dtype == face.V.dtype
    assert mesh.F.tobytes() == face.F.tobytes() and mesh.F.dtype == face.F.dtype
    assert list(mesh.landmarks) == list(face.landmarks)
    assert all(mesh.landmarks[n].tobytes() == face.landmarks[n].tobytes() for n in face.landmarks)
    assert mesh.name == "flat disk" and cache.get_mesh(k, name="other.wrl").name == "other.wrl"

    names = DescriptorConfig().reference
    assert cache.put_potentials(k, U, names)
    U2, names2 = cache.get_potentials(k)
    assert U2.tobytes() == U.tobytes() and U2.shape == U.shape and names2 == names

    assert cache.put_descriptor(k, descriptor)
    d = cache.get_descriptor(k)
    for name in ("points", "mask", "level_values", "angles", "center", "frame", "reference_points"):
        a, b = getattr(d, name), getattr(descriptor, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    assert d.config == descriptor.config and d.version == descriptor.version
    assert json.dumps(d.meta, sort_keys=True) == json.dumps(descriptor.meta, sort_keys=True)
    assert cache.stats == CacheStats(hits=4, misses=0, corrupt=0, writes=3, write_errors=0)


def test_a_mesh_without_landmarks_round_trips(cache):
    V, F = surfaces.icosphere(1.0, subdivisions=1)
    k = key("bare")
    cache.put_mesh(k, FaceMesh(V, F))
    assert cache.get_mesh(k).landmarks == {}


def test_entries_live_under_stage_and_key_prefix(cache, face):
    k = mesh_key(face)
    cache.put_mesh(k, face)
    assert cache.path("preprocess", k) == cache.root / "preprocess" / k[:2] / f"{k}.npz"
    assert entries(cache.root) == [cache.path("preprocess", k)]
    assert ("preprocess", k) in cache and ("descriptor", k) not in cache
    with np.load(cache.path("preprocess", k), allow_pickle=False) as data:  # plain npz, no pickle
        assert {"V", "F", "landmark_names", "landmark_points"} <= set(data.files)
    with pytest.raises(ValueError, match="stage must be one of"):
        cache.path("geodesics", k)


def test_hits_and_misses_are_counted_and_get_or_compute_computes_once(cache, face):
    calls = []

    def compute():
        calls.append(1)
        return face

    k = mesh_key(face)
    assert cache.get_mesh(k) is None
    assert cache.stats.misses == 1
    first = cache.get_or_compute("preprocess", k, compute)
    second = cache.get_or_compute("preprocess", k, compute)
    assert len(calls) == 1 and first is face and second.V.tobytes() == face.V.tobytes()
    assert cache.stats == CacheStats(hits=1, misses=2, corrupt=0, writes=1, write_errors=0)
    pk = key("pot")
    U, names = cache.get_or_compute("potentials", pk, lambda: (np.zeros((1, 5)), ("nose_tip",)))
    assert cache.get_or_compute("potentials", pk, lambda: pytest.fail("recomputed"))[1] == ("nose_tip",)


def test_an_interrupted_run_resumes_from_the_entries_already_written(tmp_path, face, described):
    U, descriptor = described
    first = Cache(tmp_path / "c")
    keys = [key("scan", i) for i in range(3)]
    for k in keys[:2]:  # the run "stops" after two scans
        first.put_descriptor(k, descriptor)
    second = Cache(tmp_path / "c")
    done = [second.get_descriptor(k) is not None for k in keys]
    assert done == [True, True, False]
    assert second.stats.hits == 2 and second.stats.misses == 1


def test_stats_from_worker_processes_add_up():
    total = CacheStats(hits=1, writes=2) + CacheStats(hits=3, misses=1, corrupt=1)
    assert total == CacheStats(hits=4, misses=1, corrupt=1, writes=2, write_errors=0)
    assert "4 hits" in total.summary() and total.to_dict()["writes"] == 2


# ------------------------------------------------------------------ corrupt entries


def _empty(path: Path):
    path.write_bytes(b"")


def _not_an_archive(path: Path):
    with path.open("wb") as f:
        np.save(f, np.arange(3))


def _other_payload(path: Path):
    """A well-formed archive whose payload does not match its checksum (the zip CRCs are fine)."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["V"] = arrays["V"] + 1.0
    with path.open("wb") as f:
        np.savez(f, **arrays)


def _wrong_header(path: Path):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays["__tprl_cache__"]))
    header["key"] = "0" * 64
    arrays["__tprl_cache__"] = np.array(json.dumps(header))
    with path.open("wb") as f:
        np.savez(f, **arrays)


@pytest.mark.parametrize("damage", [flip_bytes, truncate, _empty, _not_an_archive, _other_payload, _wrong_header])
def test_a_corrupt_entry_is_detected_reported_recomputed_and_rewritten(cache, face, damage, caplog):
    k = mesh_key(face)
    cache.put_mesh(k, face)
    path = cache.path("preprocess", k)
    damage(path)
    calls = []

    def compute():
        calls.append(1)
        return face

    with caplog.at_level(logging.WARNING, logger="tprl.cache"):
        mesh = cache.get_or_compute("preprocess", k, compute)
    assert calls == [1] and mesh is face
    assert cache.stats.corrupt == 1 and cache.stats.misses == 1 and cache.stats.hits == 0
    assert cache.stats.writes == 2  # the first put and the rewrite
    assert any("corrupt cache entry" in r.getMessage() and str(path) in r.getMessage() for r in caplog.records)
    again = Cache(cache.root).get_mesh(k)  # the rewritten entry is good
    assert again is not None and again.V.tobytes() == face.V.tobytes()


def test_a_verified_entry_that_makes_no_valid_payload_is_corrupt(cache):
    k = key("bad potentials")
    cache.put_arrays("potentials", k, {"U": np.zeros((2, 3)), "names": np.array(["nose_tip"])})
    assert cache.get_potentials(k) is None
    assert cache.stats.corrupt == 1 and cache.stats.hits == 0
    assert not cache.path("potentials", k).exists()


# ------------------------------------------------------------------ failed writes


class _FullDisk(io.FileIO):
    """A file that takes a few hundred bytes, then fails as a full disk does."""

    room = 300

    def write(self, b):
        b = memoryview(b).cast("B")
        if len(b) > self.room:
            super().write(b[: self.room])
            type(self).room = 0
            raise OSError(errno.ENOSPC, "No space left on device")
        type(self).room -= len(b)
        return super().write(b)


def test_a_full_disk_leaves_no_entry_and_no_temp_file_and_the_computation_goes_on(
        cache, face, described, monkeypatch, caplog):
    _, descriptor = described
    monkeypatch.setattr(_FullDisk, "room", 300)
    cache.put_mesh(key("earlier"), face)  # an entry written before the disk filled up
    before = entries(cache.root)
    real_fdopen = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda fd, mode="r", *a, **kw: _FullDisk(fd, "wb") if mode == "wb"
                        else real_fdopen(fd, mode, *a, **kw))
    k = key("full")
    with caplog.at_level(logging.WARNING, logger="tprl.cache"):
        value = cache.get_or_compute("descriptor", k, lambda: descriptor)
        assert cache.put_mesh(key("full 2"), face) is False
    assert value is descriptor
    assert entries(cache.root) == before  # no entry, no temporary file
    assert cache.stats.write_errors == 2 and cache.stats.writes == 1
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "No space left on device" in warnings[0].getMessage()
    monkeypatch.undo()
    assert cache.get_descriptor(k) is None  # a miss, not a corrupt entry
    assert cache.stats.corrupt == 0


def test_an_unwritable_cache_folder_does_not_stop_the_computation(tmp_path, face):
    blocker = tmp_path / "blocked"
    blocker.mkdir()
    (blocker / "preprocess").write_text("a file where a folder should be")
    cache = Cache(blocker)
    assert cache.get_or_compute("preprocess", mesh_key(face), lambda: face) is face
    assert cache.stats.write_errors == 1


# ------------------------------------------------------------------ info, clear, location


def test_info_and_clear(cache, face, described):
    U, descriptor = described
    assert cache.info().total_entries == 0  # the folder does not exist yet
    for i in range(3):
        cache.put_mesh(key("m", i), face)
    cache.put_potentials(key("p"), U, DescriptorConfig().reference)
    cache.put_descriptor(key("d"), descriptor)
    stray = cache.root / "notes.txt"
    stray.write_text("not the cache's")
    leftover = cache.path("potentials", key("p")).parent / ".x.npz.1234abcd.tmp"
    leftover.write_bytes(b"partial")
    info = cache.info()
    assert info.root == cache.root
    assert info.entries == {"preprocess": 3, "potentials": 1, "descriptor": 1, "pairs": 0}
    assert info.total_bytes == sum(p.stat().st_size for p in cache.root.rglob("*.npz")) > 0
    assert info.temp_files == 1 and info.to_dict()["total_entries"] == 5

    assert cache.clear("potentials") == 1
    assert cache.info().entries == {"preprocess": 3, "potentials": 0, "descriptor": 1, "pairs": 0}
    assert not leftover.exists() and not (cache.root / "potentials").exists()
    assert cache.clear() == 4
    assert cache.info().total_entries == 0
    assert stray.read_text() == "not the cache's"  # only the cache's own files go
    assert sorted(p.name for p in cache.root.iterdir()) == ["notes.txt"]
    with pytest.raises(ValueError, match="stage must be one of"):
        cache.clear("meshes")


# ------------------------------------------------------------------ verify


def _age(path: Path, hours: float):
    then = time.time() - hours * 3600
    os.utime(path, (then, then))


def test_verify_removes_exactly_the_damaged_files_and_keeps_the_good_ones(cache, face, described, monkeypatch):
    U, descriptor = described
    names = DescriptorConfig().reference
    meshes = [key("mesh", i) for i in range(8)]
    for k in meshes:
        cache.put_mesh(k, face)
    cache.put_potentials(key("p"), U, names)
    cache.put_descriptor(key("d"), descriptor)
    cache.pair_values(key("metric"), [key("a"), key("b")], [key("a"), key("b"), key("c")], ([0, 0, 1], [1, 2, 2]),
                      lambda I, J: np.ones((len(I), 4)))   # two rows of per-curve distances
    undecodable = key("two rows, one name")  # its checksum holds, but it makes no potentials
    cache.put_arrays("potentials", undecodable, {"U": np.zeros((2, 3)), "names": np.array(["nose_tip"])})
    monkeypatch.setattr(cache_module, "code_fingerprint", lambda: "0" * 64)
    stale = key("made by other code")
    cache.put_mesh(stale, face)
    monkeypatch.undo()
    damages = {meshes[0]: (flip_bytes, ""), meshes[1]: (truncate, ""), meshes[2]: (_empty, "the file is empty"),
               meshes[3]: (_not_an_archive, "not an npz archive"), meshes[4]: (_other_payload, "checksum mismatch"),
               meshes[5]: (_wrong_header, "header key is")}
    for k, (damage, _) in damages.items():
        damage(cache.path("preprocess", k))
    folder = cache.path("potentials", key("p")).parent
    old_temp, new_temp = folder / ".a.npz.00000000.tmp", folder / ".b.npz.11111111.tmp"
    old_temp.write_bytes(b"half an entry")
    new_temp.write_bytes(b"being written")
    _age(old_temp, 2.0)
    stray = cache.root / "notes.txt"
    stray.write_text("not the cache's")

    report = cache.verify()
    reasons = {b.path: b.reason for b in report.bad}
    damaged = {cache.path("preprocess", k) for k in damages} | {cache.path("potentials", undecodable)}
    assert set(reasons) == damaged | {old_temp}
    for k, (_, reason) in damages.items():
        assert reason in reasons[cache.path("preprocess", k)]
    assert "potentials of shape (2, 3) (float64) for 1 names" in reasons[cache.path("potentials", undecodable)]
    assert "writer that stopped" in reasons[old_temp]
    assert all(b.removed for b in report.bad) and not report.healthy and report.not_removed == ()
    assert report.good == {"preprocess": 2, "potentials": 1, "descriptor": 1, "pairs": 2} and report.pairs == 3
    assert report.stale == {"preprocess": 1, "potentials": 0, "descriptor": 0, "pairs": 0}
    assert report.removed("preprocess") == 6 and report.removed("potentials") == 1 and report.temp_in_progress == 1
    assert not any(path.exists() for path in damaged | {old_temp})
    assert new_temp.exists() and stray.exists() and cache.path("preprocess", stale).exists()
    # the good ones still read, and a second verification finds nothing wrong
    assert all(cache.get_mesh(k) is not None for k in meshes[6:]) and cache.get_descriptor(key("d")) is not None
    again = cache.verify()
    assert again.healthy and again.good == report.good and again.stale == report.stale


def test_verify_records_its_result_and_info_reports_it(cache, face):
    assert cache.info().last_verified is None
    cache.put_mesh(key("a"), face)
    cache.put_mesh(key("b"), face)
    truncate(cache.path("preprocess", key("b")))
    report = cache.verify()
    record = cache.info().last_verified
    assert record == json.loads((cache.root / "verified.json").read_text())
    assert record["time"] == report.time and record["good"]["preprocess"] == 1
    assert record["removed"]["preprocess"] == 1 and record["fingerprint"] == code_fingerprint()
    assert not list(cache.root.glob(".*.tmp"))  # written atomically
    (cache.root / "verified.json").write_text("{not json")
    assert cache.info().last_verified is None  # an unreadable record: never verified, as far as we know
    cache.verify()
    assert cache.clear() == 1 and cache.info().last_verified is None  # nothing left that it described


def test_verify_of_a_folder_not_yet_made_creates_nothing(tmp_path):
    report = Cache(tmp_path / "new").verify()
    assert report.healthy and sum(report.good.values()) == 0 and not (tmp_path / "new").exists()
    with pytest.raises(cache_module.TprlError, match="disabled"):
        NullCache().verify()


def test_cache_folder_is_the_argument_else_the_environment_else_the_user_cache(monkeypatch, tmp_path):
    import platformdirs

    monkeypatch.setenv("TPRL_CACHE_DIR", str(tmp_path / "env"))
    assert default_cache_dir(tmp_path / "arg") == tmp_path / "arg"
    assert default_cache_dir() == tmp_path / "env"
    monkeypatch.setenv("TPRL_CACHE_DIR", "")
    assert default_cache_dir() == Path(platformdirs.user_cache_dir("tprl"))
    monkeypatch.delenv("TPRL_CACHE_DIR")
    assert default_cache_dir() == Path(platformdirs.user_cache_dir("tprl"))
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_cache_dir("~/c") == tmp_path / "c"
    assert isinstance(open_cache(tmp_path / "x"), Cache) and open_cache(tmp_path / "x").root == tmp_path / "x"
    assert isinstance(open_cache(tmp_path / "x", enabled=False), NullCache)


def test_a_file_is_no_cache_folder(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        Cache(tmp_path / "f")
    with pytest.raises(ValueError, match="NullCache"):
        Cache("")


def test_the_null_cache_stores_nothing(tmp_path, face, described, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _, descriptor = described
    null = Cache.disabled()
    assert isinstance(null, NullCache) and not null.enabled and Cache(tmp_path / "c").enabled
    calls = []
    for _ in range(2):
        null.get_or_compute("preprocess", mesh_key(face), lambda: calls.append(1) or face)
    assert len(calls) == 2
    assert null.put_descriptor(key("d"), descriptor) is False
    assert null.get_descriptor(key("d")) is None and ("descriptor", key("d")) not in null
    assert null.info().total_entries == 0 and null.info().root is None and null.clear() == 0
    assert null.stats == CacheStats()
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ command line


def test_cache_info_and_clear_commands(tmp_path, face, capsys, monkeypatch):
    root = tmp_path / "c"
    cache = Cache(root)
    cache.put_mesh(key("a"), face)
    cache.put_mesh(key("b"), face)
    assert run(["cache", "info", "--cache-dir", str(root)]) == 0
    out = capsys.readouterr().out
    assert str(root) in out and "preprocess" in out and "2 entries" in out

    monkeypatch.setenv("TPRL_CACHE_DIR", str(root))  # found through the environment
    assert run(["cache", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["root"] == str(root) and info["entries"]["preprocess"] == 2 and info["total_bytes"] > 0

    assert run(["cache", "clear", "--stage", "descriptor"]) == 0
    assert "removed 0 descriptor entries" in capsys.readouterr().out
    assert run(["cache", "clear", "--cache-dir", str(root)]) == 0
    assert "removed 2 entries" in capsys.readouterr().out
    assert Cache(root).info().total_entries == 0


def test_cache_verify_command_exit_status_and_info_afterwards(tmp_path, face, capsys):
    root = tmp_path / "c"
    cache = Cache(root)
    for name in "abc":
        cache.put_mesh(key(name), face)
    assert run(["cache", "info", "--cache-dir", str(root)]) == 0
    assert "never verified" in capsys.readouterr().out

    assert run(["cache", "verify", "--cache-dir", str(root)]) == 0
    out = capsys.readouterr().out
    assert "the cache is healthy" in out and "removed:" not in out

    bad = cache.path("preprocess", key("b"))
    flip_bytes(bad)
    from tprl.cli import main

    assert main(["cache", "verify", "--cache-dir", str(root)]) == 1  # found and removed: healthy now
    out = capsys.readouterr().out
    assert f"removed: {bad}: " in out and "1 bad files were found and removed" in out and not bad.exists()
    time_line = next(line for line in out.splitlines() if line.startswith("verified "))
    assert run(["cache", "info", "--cache-dir", str(root)]) == 0
    out = capsys.readouterr().out
    assert f"not verified since {time_line.split(' at ')[1]} (then 2 good, 0 stale, 1 bad removed)" in out
    assert "2 entries" in out

    blocked = cache.path("descriptor", key("d"))  # a folder where an entry should be: unreadable, undeletable
    blocked.mkdir(parents=True)
    assert run(["cache", "verify", "--cache-dir", str(root), "--json"]) == 2
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == 2 and report["not_removed"] == 1 and report["good"]["preprocess"] == 2
    assert [b["path"] for b in report["bad"]] == [str(blocked)] and "cannot delete it" in report["bad"][0]["reason"]
    assert run(["cache", "info", "--cache-dir", str(root), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["last_verified"]["not_removed"] == 1


def test_cache_commands_reject_an_unknown_stage(tmp_path, capsys):
    with pytest.raises(SystemExit):
        run(["cache", "clear", "--cache-dir", str(tmp_path), "--stage", "geodesics"])
    assert "invalid choice" in capsys.readouterr().err


def test_cache_info_on_a_folder_not_yet_made(tmp_path, capsys):
    assert run(["cache", "info", "--cache-dir", str(tmp_path / "new")]) == 0
    assert "does not exist yet" in capsys.readouterr().out


def test_stages_are_the_four_cached_results():
    assert STAGES == ("preprocess", "potentials", "descriptor", "pairs")


def test_a_cache_pickles_for_worker_processes(cache, face):
    import pickle

    cache.put_mesh(key("w"), face)
    copy = pickle.loads(pickle.dumps(cache))
    assert copy.root == cache.root and copy.get_mesh(key("w")) is not None
    assert isinstance(pickle.loads(pickle.dumps(NullCache())), NullCache)
