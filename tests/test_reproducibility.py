"""The study's numbers do not depend on how many threads the libraries use (issue 15).

Each run is a fresh process, since the thread counts are read when the
libraries load.  What does depend on the machine (the built-in faces'
triangulation, through numpy's SIMD kernels and OpenBLAS's) is measured by
``experiments/reproducibility.py``, not tested: on another machine the
emulated settings would change nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

# A small study end to end without the cache; saves each stage's output.
_STUDY = """
import sys
import numpy as np
import open3d as o3d
o3d.utility.set_max_threads(int(sys.argv[1]))
from tprl.study import StudyConfig, run_study

r = run_study(StudyConfig.from_options(subjects=2, expressions=("NE", "HA", "SU"), target_vertices=3000,
                                       levels=8, lines=12, cache=False))
arrays = {}
for k, (m, d) in enumerate(zip(r.meshes, r.descriptors)):
    arrays |= {f"mesh{k}/V": m.V, f"mesh{k}/F": m.F, f"descriptor{k}/points": d.points,
               f"descriptor{k}/frame": d.frame}
arrays |= {f"distances/{name}": m.values for name, m in r.matrices.items()}
np.savez(sys.argv[2], **arrays)
"""


def _stages(threads: int, path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    env |= {"OMP_NUM_THREADS": str(threads), "OPENBLAS_NUM_THREADS": str(threads),
            "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))}
    subprocess.run([sys.executable, "-c", _STUDY, str(threads), str(path)], env=env, check=True)
    with np.load(path) as z:
        return {name: z[name] for name in z.files}


@pytest.mark.slow
def test_every_stage_is_the_same_on_1_and_4_threads(tmp_path):
    # OpenMP (pymeshlab, libigl), OpenBLAS and open3d (ICP) on 1 and on 4 threads
    one, four = _stages(1, tmp_path / "one.npz"), _stages(4, tmp_path / "four.npz")
    assert one.keys() == four.keys() and "distances/baseline_mesh_icp" in one
    for name in one:
        if name.startswith("mesh"):
            # the remeshed faces to the bit: the remeshing turns an ulp of its input into another mesh
            np.testing.assert_array_equal(one[name], four[name], err_msg=name)
        else:
            # after it, an ulp stays an ulp (a BLAS reduction split across threads rounds differently);
            # a thread-dependent ICP that converged elsewhere would differ by far more
            np.testing.assert_allclose(one[name], four[name], rtol=1e-9, atol=1e-9, err_msg=name)
