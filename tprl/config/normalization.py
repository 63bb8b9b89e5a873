"""The names of the score normalizations (:mod:`tprl.normalization` computes them).

Kept apart from the computation, which needs numpy, so that the command line
(``tprl compare --score-norm``) lists them without importing it.
"""

from __future__ import annotations

__all__ = ["SCORE_NORMS", "normalized_name", "unnormalized_name"]

#: ``none``, Z-norm (gallery side), T-norm (probe side), S-norm (their mean), adaptive S-norm (top-k cohort).
SCORE_NORMS = ("none", "z", "t", "s", "as")


def normalized_name(metric: str, norm: str) -> str:
    """The name a study gives ``metric`` normalized by ``norm``: ``"fusion+s"``."""
    return f"{metric}+{norm}"


def unnormalized_name(name: str) -> str | None:
    """The metric a normalized name was made from (``"fusion+s"`` -> ``"fusion"``), None for a plain metric."""
    return name.rpartition("+")[0] or None
