"""BU-3DFE's expression codes, which every source of faces labels its scans with.

Kept apart from the scan records (:mod:`tprl.data.scan`, which exports them
too), which need numpy, so that the configurations and the command line can
name them cheaply.
"""

from __future__ import annotations

__all__ = ["EXPRESSIONS", "EXPRESSION_NAMES"]

#: BU-3DFE's expression codes: neutral, then the six prototypic expressions.
EXPRESSIONS = ("NE", "AN", "DI", "FE", "HA", "SA", "SU")
EXPRESSION_NAMES = {
    "NE": "neutral", "AN": "anger", "DI": "disgust", "FE": "fear",
    "HA": "happiness", "SA": "sadness", "SU": "surprise",
}
