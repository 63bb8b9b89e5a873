"""The names of the geodesic methods (:mod:`tprl.geodesics`) and of the surfaces they are checked on.

Kept apart from the solvers, which need scipy and libigl, so that the
configurations and the command line's options can name them cheaply.
"""

from __future__ import annotations

__all__ = ["METHODS", "BUILTIN_SURFACES"]

#: The geodesic methods, in order of speed.
METHODS = ("dijkstra", "heat", "exact")

#: The built-in surfaces with analytic geodesics that the cross-check can run on
#: (:func:`tprl.geodesic_check.builtin_case`).
BUILTIN_SURFACES = ("sphere", "disk")
