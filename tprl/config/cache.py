"""Where the cache of :mod:`tprl.cache` lives and what it holds: the names its options and commands use.

Kept apart from the cache, which needs numpy, so that the command line
(``tprl cache``) makes its options without importing it.
"""

from __future__ import annotations

__all__ = ["STAGES", "ENV_VAR", "STALE_TEMP_SECONDS"]

#: The stages the cache stores, each in its own sub-folder.
STAGES = ("preprocess", "potentials", "descriptor", "pairs")
#: The environment variable that names the cache folder.
ENV_VAR = "TPRL_CACHE_DIR"
#: A temporary file untouched for this long (seconds) was left by a writer that stopped; younger ones may
#: belong to a writer at work in another process (a write takes well under a minute).
STALE_TEMP_SECONDS = 3600
