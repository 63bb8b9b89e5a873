"""Benchmark of one geodesic set-up per scan (issue 16; prints a table, not a test).

Each scan of the paper's study is described four ways (3PRL, the level and
radial baselines on the same three potentials, the unipolar baseline on the
nose tip's).  Before, every set of point sources was inserted into the mesh
for its own call, so a scan cost one refinement and one factorization per
reference set (two: the three points, the nose tip), and four calls of
``describe`` cost four.  Now the scan's landmarks are inserted once and one
solver serves every potential.  "before" is emulated by a new solver per
call; both run back to back on the same faces, alternating.

Pre-processing moves every landmark onto a vertex, and a point on a vertex
adds none to the mesh: on the study's faces the old code already made one
set-up per scan.  The second half of the table moves each landmark inside a
triangle beside it (as a landmark file gives points on an unprocessed mesh),
where the old code refined the mesh and factorized it again for every call.

    python benchmarks/bench_solver.py [--scans 6] [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import statistics
import time

import numpy as np

from tprl.descriptor import describe, describe_stages, descriptor_from_stages, landmark_solver
from tprl.geodesics import GeodesicSolver
from tprl.preprocess import preprocess
from tprl.study import StudyConfig, load_source


def _configs(base):
    """The four descriptions the study makes of each scan (``tprl.study``)."""
    return [base, dataclasses.replace(base, representation="levels"),
            dataclasses.replace(base, representation="radial"),
            dataclasses.replace(base, reference=("nose_tip",), axis="surface")]


def study_scan_before(mesh, base):
    """The study's scan as it was: potentials per reference set, each set inserted for its own call."""
    solver = GeodesicSolver(mesh.V, mesh.F, method=base.geodesic, heat_time_factor=base.heat_time_factor)
    potentials = {}
    for c in _configs(base):
        if c.reference not in potentials:
            potentials[c.reference] = solver.distances(mesh.landmark_points(c.reference))
        descriptor_from_stages(describe_stages(mesh, c, potentials=potentials[c.reference]))
    return solver.setups


def study_scan_after(mesh, base):
    """The study's scan now: the landmarks of all four inserted once, one solver."""
    solver = landmark_solver(mesh, base)
    potentials = {}
    for c in _configs(base):
        if c.reference not in potentials:
            potentials[c.reference] = solver.distances(mesh.landmark_points(c.reference))
        descriptor_from_stages(describe_stages(mesh, c, potentials=potentials[c.reference]))
    return solver.setups


def describe_each(mesh, base):
    """``describe`` four times as it was: each call with a solver of its own, inserting its sources for the call."""
    setups = 0
    for c in _configs(base):
        solver = GeodesicSolver(mesh.V, mesh.F, method=c.geodesic, heat_time_factor=c.heat_time_factor)
        describe(mesh, c, solver=solver)
        setups += solver.setups
    return setups


def describe_shared(mesh, base):
    """``describe`` four times on one solver."""
    solver = landmark_solver(mesh, base)
    for c in _configs(base):
        describe(mesh, c, solver=solver)
    return solver.setups


def off_vertices(mesh):
    """The mesh with each landmark moved from its vertex into a triangle beside it (barycentric 0.6, 0.2, 0.2)."""
    moved = {}
    for name, p in mesh.landmarks.items():
        v = int(np.argmin(np.linalg.norm(mesh.V - p, axis=1)))
        tri = mesh.F[np.flatnonzero((mesh.F == v).any(axis=1))[0]]
        others = [u for u in tri if u != v]
        moved[name] = 0.6 * mesh.V[v] + 0.2 * mesh.V[others[0]] + 0.2 * mesh.V[others[1]]
    return mesh.with_landmarks(moved)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=6, help="scans of the paper's study to time")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    study = StudyConfig()
    data = load_source(study)
    meshes = [preprocess(data[i].mesh, study.preprocess).mesh for i in range(min(args.scans, len(data)))]
    pairs = [("study scan", study_scan_before, study_scan_after), ("describe x4", describe_each, describe_shared)]
    faces = {"landmarks on vertices": meshes, "landmarks inside triangles": [off_vertices(m) for m in meshes]}
    print(f"{len(meshes)} built-in faces of the study, {study.preprocess.target_vertices} vertices each, K="
          f"{study.descriptor.levels}, M={study.descriptor.lines}; per scan: median over scans of the median of "
          f"{args.repeat} runs (a shared machine: compare the ratios)")
    print(f"{'faces':<27} {'case':<22} {'set-ups/scan':>12} {'before [s]':>11} {'after [s]':>10} {'ratio':>6}")
    for (where, face_set), method, (name, before, after) in itertools.product(faces.items(), ("heat", "dijkstra"),
                                                                              pairs):
        base = dataclasses.replace(study.descriptor, geodesic=method)
        times, setups = {before: [], after: []}, {}
        for mesh in face_set:
            runs = {before: [], after: []}
            for _ in range(args.repeat):
                for fn in (before, after):  # alternate, so both see the same machine load
                    start = time.perf_counter()
                    setups[fn] = fn(mesh, base)
                    runs[fn].append(time.perf_counter() - start)
            for fn in runs:
                times[fn].append(statistics.median(runs[fn]))
        t0, t1 = statistics.median(times[before]), statistics.median(times[after])
        print(f"{where:<27} {name + f' ({method})':<22} {f'{setups[before]} -> {setups[after]}':>12} "
              f"{t0:11.3f} {t1:10.3f} {t0 / t1:6.2f}")

if __name__ == "__main__":
    main()
