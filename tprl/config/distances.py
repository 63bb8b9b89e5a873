"""The names of the distances between two descriptors (:data:`tprl.distances.METRICS` holds their functions).

Kept apart from the distances, which need scipy, so that the command line
(``tprl compare --metric``) can list them without importing it.
"""

from __future__ import annotations

from .matching import CURVE_METRICS

__all__ = ["POINT_METRICS", "DESCRIPTOR_METRICS"]

#: The metrics of the 3PRL point sets: ICP + Hausdorff (the paper's), the same divided by the diagonal
#: of the two aligned sets, and the RMS of the corresponding points after a closed-form alignment.
POINT_METRICS = ("hausdorff", "hausdorff_normalized", "indexed")
#: Every metric between two descriptors, in the order of :data:`tprl.distances.METRICS`: the point-set
#: metrics, then the curve matchers.
DESCRIPTOR_METRICS = (*POINT_METRICS, *CURVE_METRICS)
