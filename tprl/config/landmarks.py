"""The names of the landmarks every stage relies on.

Kept apart from the mesh record (:mod:`tprl.mesh`, which exports them too),
which needs numpy, so that the configurations can name them cheaply.
"""

from __future__ import annotations

__all__ = ["REFERENCE_LANDMARKS"]

#: Names of the paper's three reference points, in the order the CLI and the
#: landmark files use: right eye outer corner, left eye outer corner, nose tip.
REFERENCE_LANDMARKS = ("right_eye_outer", "left_eye_outer", "nose_tip")
