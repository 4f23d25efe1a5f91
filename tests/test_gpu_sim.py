"""The CUDA backend (``engine.device = "cuda"``) on numba's CUDA simulator: the same integer
errors (and colour terms [e_S, c_A]) as the CPU path, and bitwise-equal transforms / vertices, on tiny inputs. Runs in a
subprocess (the simulator is chosen when numba.cuda is first imported)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pfmocap.errors import ConfigError


def _numba_cuda_importable() -> bool:
    try:
        import numba.cuda  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _numba_cuda_importable(), reason="numba-cuda is not installed (pip install numba-cuda)")
def test_cuda_backend_on_simulator_equals_cpu():
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", PFMOCAP_THREADS="1", NUMBA_NUM_THREADS="1")
    script = Path(__file__).with_name("_gpu_sim_check.py")
    r = subprocess.run([sys.executable, str(script), "3"], env=env, capture_output=True, text=True,
                       timeout=600, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["fk_bitwise"] and rep["vertices_bitwise"]
    for s in ("scale1", "scale2"):
        assert rep[s]["cpu"] == rep[s]["gpu"]
        assert rep[s]["reuse"]  # smaller and larger batches on the kept device buffers
        assert min(min(row) for row in rep[s]["cpu"]) > 0  # a real comparison: non-trivial errors
    for s in ("appearance1", "appearance2"):  # the colour score's [e_S, c_A]
        assert rep[s]["cpu"] == rep[s]["gpu"]
        assert rep[s]["reuse"]
        terms = np.array(rep[s]["cpu"])
        assert terms[..., 0].min() > 0 and terms[..., 1].max() > 0


def test_cuda_device_without_gpu_is_a_config_error():
    """On a machine without a GPU (and without the simulator) device = 'cuda' fails clearly."""
    from pfmocap.tracking.gpu import cuda_available

    if cuda_available():
        pytest.skip("a CUDA device (or the simulator) is present here")
    from pfmocap.body import BodySize, make_skeleton
    from pfmocap.render.synthetic import ring_rig
    from pfmocap.tracking.gpu import CudaLikelihood
    from pfmocap.tracking.scoring import BodyModel

    body = BodyModel.build(make_skeleton("reduced"), BodySize.from_height(1.7))
    with pytest.raises(ConfigError, match="cuda"):
        CudaLikelihood(body, ring_rig(2, size=(40, 30)), 0.05)
