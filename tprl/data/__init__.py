"""Face data: one record for all sources, and the sources themselves.

- :mod:`tprl.data.scan`: :class:`FaceScan`, :class:`FaceDataset` (lazy, selectable).
- :mod:`tprl.data.synthetic`: the built-in procedural population (the default).
- :mod:`tprl.data.sfm`: a population from the Surrey Face Model (extra ``tprl[sfm]``).
- :mod:`tprl.data.bu3dfe`, :mod:`tprl.data.bosphorus`, :mod:`tprl.data.frgc`:
  readers for the public 3D face databases (one module per format).
- :mod:`tprl.data.manifest`: any collection of scans listed in a CSV file.
"""

from .artifacts import Artifacts
from .population import face_statistics
from .scan import EXPRESSION_NAMES, EXPRESSIONS, FaceDataset, FaceScan, ScanInfo
from .synthetic import synthetic_population

__all__ = ["EXPRESSIONS", "EXPRESSION_NAMES", "ScanInfo", "FaceScan", "FaceDataset", "Artifacts",
           "face_statistics", "synthetic_population"]
