"""The names of the score normalizations (:mod:`tprl.normalization` computes them).

Kept apart from the computation, which needs numpy, so that the command line
(``tprl compare --score-norm``) lists them without importing it.
"""

from __future__ import annotations

__all__ = ["SCORE_NORMS"]

#: ``none``, Z-norm (gallery side), T-norm (probe side), S-norm (their mean), adaptive S-norm (top-k cohort).
SCORE_NORMS = ("none", "z", "t", "s", "as")
