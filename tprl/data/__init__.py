"""Face data: one record for all sources, and the sources themselves.

- :mod:`tprl.data.scan`: :class:`FaceScan`, :class:`FaceDataset`.
"""

from .scan import EXPRESSION_NAMES, EXPRESSIONS, FaceDataset, FaceScan, ScanInfo

__all__ = ["EXPRESSIONS", "EXPRESSION_NAMES", "ScanInfo", "FaceScan", "FaceDataset"]
