"""Cross-check of the geodesic methods: how far each is from the exact distances, and how fast.

The paper uses Dijkstra on the mesh edges.  Before trusting a potential, a
researcher wants to know how far it is from the truth on their own meshes:
:func:`geodesics_check` runs every method from the same sources and reports
the relative error of each against libigl's exact geodesics (and against an
analytic truth when one is known, as on the built-in sphere and disk).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from .config.geodesics import BUILTIN_SURFACES, METHODS
from .geodesics import GeodesicSolver, parse_sources
from .mesh import validate_mesh

__all__ = ["MethodCheck", "GeodesicsCheck", "geodesics_check", "relative_errors", "builtin_case", "BUILTIN_SURFACES"]


@dataclass(frozen=True)
class MethodCheck:
    """One method's accuracy and time in a :class:`GeodesicsCheck`.

    Errors are relative, ``|d - d_ref| / d_ref``, over the vertices farther
    than ``min_fraction`` of the largest reference distance from each source.
    ``None`` where no such reference was available.
    """

    method: str
    seconds: float
    mean_error_vs_exact: float | None
    max_error_vs_exact: float | None
    mean_error_vs_truth: float | None = None
    max_error_vs_truth: float | None = None


@dataclass(frozen=True)
class GeodesicsCheck:
    """The result of :func:`geodesics_check`."""

    mesh: str
    n_vertices: int
    n_faces: int
    sources: tuple[int, ...]
    truth: str | None
    min_fraction: float
    rows: tuple[MethodCheck, ...]

    def row(self, method: str) -> MethodCheck:
        for r in self.rows:
            if r.method == method:
                return r
        raise KeyError(f"method {method!r} was not checked (checked: {[r.method for r in self.rows]})")

    def to_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        """A plain-text table, one line per method."""
        pct = lambda x: "      -" if x is None else f"{100 * x:6.3f}%"  # noqa: E731
        lines = [
            f"{self.mesh}: {self.n_vertices} vertices, {self.n_faces} faces, "
            f"sources {list(self.sources)}; relative errors beyond {self.min_fraction:.0%} of the max distance",
            f"{'method':<9} {'time [s]':>9}  {'mean vs exact':>13} {'max vs exact':>12}"
            + (f"  {'mean vs ' + self.truth:>17} {'max vs ' + self.truth:>16}" if self.truth else ""),
        ]
        for r in self.rows:
            line = (f"{r.method:<9} {r.seconds:9.4f}  {pct(r.mean_error_vs_exact):>13} "
                    f"{pct(r.max_error_vs_exact):>12}")
            if self.truth:
                line += f"  {pct(r.mean_error_vs_truth):>17} {pct(r.max_error_vs_truth):>16}"
            lines.append(line)
        return "\n".join(lines)


def relative_errors(D, reference, *, min_fraction: float = 0.1):
    """Relative errors of distances ``D`` against ``reference``, both (k, n).

    Only vertices with ``reference > min_fraction * reference.max()`` (per
    source) count, so that the near-zero distances around each source do not
    dominate.

    Returns
    -------
    mean, max : float
    """
    D = np.atleast_2d(D)
    reference = np.atleast_2d(reference)
    if D.shape != reference.shape:
        raise ValueError(f"D has shape {D.shape} but reference has {reference.shape}")
    finite = np.isfinite(reference)
    cut = min_fraction * np.where(finite, reference, 0).max(axis=1, keepdims=True)
    mask = finite & (reference > cut)
    err = np.abs(D[mask] - reference[mask]) / reference[mask]
    return float(err.mean()), float(err.max())


def geodesics_check(V, F, sources, *, methods=METHODS, truth=None, truth_name: str = "truth",
                    heat_time_factor: float = 1.0, min_fraction: float = 0.1, name: str = "mesh"):
    """Run the geodesic methods from the same sources and compare them.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    sources : (k,) int array_like
        Source vertex indices.
    methods : sequence of str
        Methods to time; ``"exact"`` is always computed, as the reference.
    truth : (k, n) float64, optional
        Known true distances (an analytic surface), compared against too.
    truth_name : str
        How to label the truth in the table (e.g. ``"great circle"``).
    heat_time_factor : float
        Heat method time step in units of the squared mean edge length.
    min_fraction : float
        Vertices nearer than this fraction of the max distance are left out
        of the relative errors.
    name : str
        The mesh's name in the report.

    Returns
    -------
    GeodesicsCheck
        One row per method; each time covers the solver's set-up and the solves.
    """
    V, F = validate_mesh(V, F, name=name, allow_unreferenced=False)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    if not 0 <= min_fraction < 1:
        raise ValueError(f"min_fraction must be in [0, 1), got {min_fraction!r}")
    kind, src = parse_sources(sources, len(V))
    if kind != "vertices":
        raise ValueError("geodesics_check takes vertex indices as sources")
    if truth is not None:
        truth = np.asarray(truth, dtype=np.float64)
        if truth.shape != (len(src), len(V)):
            raise ValueError(f"truth must have shape {(len(src), len(V))}, got {truth.shape}")

    results = {}
    for method in dict.fromkeys(["exact", *methods]):
        start = time.perf_counter()
        D = GeodesicSolver(V, F, method=method, heat_time_factor=heat_time_factor, name=name).distances(src)
        results[method] = (D, time.perf_counter() - start)

    exact = results["exact"][0]
    rows = []
    for method in dict.fromkeys(methods):
        D, seconds = results[method]
        vs_exact = relative_errors(D, exact, min_fraction=min_fraction)
        vs_truth = relative_errors(D, truth, min_fraction=min_fraction) if truth is not None else (None, None)
        rows.append(MethodCheck(method, seconds, *vs_exact, *vs_truth))
    return GeodesicsCheck(name, len(V), len(F), tuple(int(s) for s in src),
                          truth_name if truth is not None else None, float(min_fraction), tuple(rows))


def builtin_case(name: str):
    """A built-in surface with three sources and its analytic distances.

    ``"sphere"``: radius 50, 10,242 vertices, great-circle distances.
    ``"disk"``: flat irregular disk of radius 50, about 4,000 vertices, Euclidean distances.

    Returns
    -------
    V, F, sources, truth, truth_name
    """
    from . import surfaces

    if name == "sphere":
        V, F = surfaces.icosphere(50.0, subdivisions=5)
        sources = np.array([0, 3000, 7000], dtype=np.int64)
        truth = np.stack([surfaces.great_circle_distances(V, V[s], 50.0) for s in sources])
        return V, F, sources, truth, "great circle"
    if name == "disk":
        V, F = surfaces.flat_disk(50.0, n_vertices=4000, seed=1)
        sources = np.array([int(np.argmin(np.linalg.norm(V - c, axis=1)))
                            for c in ([0, 0, 0], [20, 10, 0], [-30, -25, 0])], dtype=np.int64)
        truth = np.linalg.norm(V[None, :, :] - V[sources][:, None, :], axis=2)
        return V, F, sources, truth, "euclidean"
    raise ValueError(f"unknown built-in surface {name!r}; choose from {', '.join(BUILTIN_SURFACES)}")
