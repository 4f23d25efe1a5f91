"""The GPU backend of the likelihood: one layer's evaluation (FK -> posed vertices -> projection
-> fold-edge spans -> XOR counts, and the appearance correlation c_A of the colour score) as CUDA
kernels (numba-cuda), ``engine.device = "cuda"``.

Each stage's kernels live with the stage (``body._cuda_kernels``, ``render._cuda``,
``observe._cuda_kernels``, ``observe.appearance._cuda_kernels``); this module uploads the body, cameras and topology once, the
observation's bit rows once per frame, and runs the chain per batch of poses. The integer
errors equal the CPU path's (:class:`pfmocap.tracking.scoring.SilhouetteScore`): the same
formulas in the same order, the DOF cosines / sines computed on the host with the CPU
kernel's own functions. Correctness is tested on numba's CUDA simulator
(``NUMBA_ENABLE_CUDASIM=1``, tests/test_gpu_sim.py); speed has NOT been measured on a GPU.
"""

from __future__ import annotations

import numpy as np

from pfmocap.errors import ConfigError

THREADS = 128


def cuda_available() -> bool:
    """True when numba-cuda is importable and sees a GPU (or the simulator is enabled)."""
    try:
        from numba import cuda
    except ImportError:
        return False
    try:
        return bool(cuda.is_available())
    except Exception:  # noqa: BLE001  (driver errors: no usable GPU)
        return False


def require_cuda() -> None:
    """Raise :class:`ConfigError` (one line) unless a CUDA GPU is usable (checked up front by
    ``pfmocap track --device cuda``, before the initialization's minutes)."""
    if not cuda_available():
        raise ConfigError("engine.device = 'cuda': numba-cuda finds no CUDA GPU (install numba-cuda "
                          "and a driver, or use device = 'cpu')")


def _blocks(n: int) -> int:
    return max(1, -(-n // THREADS))


class CudaLikelihood:
    """Silhouette errors (:meth:`errors`) and appearance terms (:meth:`terms`) of pose batches on a
    CUDA device.

    Parameters
    ----------
    body : pfmocap.tracking.scoring.BodyModel
    cams : CameraArrays at the observation's scale (``cams.scaled(obs.scale)``).
    near : near plane (m).
    """

    def __init__(self, body, cams, near: float):
        require_cuda()
        from numba import cuda

        from pfmocap.body.kinematics import _kernel_tables, _per_variant

        self.cuda = cuda
        self.body = body
        sk = body.skeleton
        parents, start, order, ax, sign, is_rot = _per_variant(_kernel_tables, sk)
        d = cuda.to_device
        self.fk_tables = tuple(d(np.ascontiguousarray(a)) for a in
                               (np.asarray(body.size.offsets, np.float64), parents, start, order, ax, sign, is_rot))
        mesh = body.mesh
        self.n_bones = sk.n_bones
        self.V = mesh.n_vertices
        self.verts = d(np.ascontiguousarray(mesh.vertices, np.float64))
        self.vbone = d(np.ascontiguousarray(mesh.vertex_bone, np.int64))
        self.part_ranges = d(np.ascontiguousarray(mesh.part_ranges, np.int64))
        self.Q = len(mesh.part_ranges)
        self.topo = tuple(d(np.ascontiguousarray(a)) for a in body.topology.kernel_args())
        self.T = body.topology.triangles.shape[0]
        self.cams = cams
        self.C = cams.n
        self.cam_arrays = tuple(d(np.ascontiguousarray(a)) for a in (cams.K, cams.dist, cams.R, cams.t, cams.size))
        self.Hm = int(cams.size[:, 1].max())
        self.near = float(near)
        self._obs = None
        self._frame = None

    def set_observation(self, obs) -> None:
        """Upload one frame's bit rows and |F & B| (once per frame; a no-op for the same frame)."""
        if self._obs is obs:
            return
        if obs.bits.shape[2] > 64:
            raise ConfigError(f"engine.device = 'cuda': images wider than 4096 px are not supported "
                              f"({obs.fg.shape[2]} px)")
        self.bits = self.cuda.to_device(np.ascontiguousarray(obs.bits))
        self.count_fb = self.cuda.to_device(np.ascontiguousarray(obs.count_fb))
        self.Hobs = obs.bits.shape[1]
        self._obs = obs

    def set_appearance(self, frame) -> None:
        """Upload one frame's per-part match rows (``AppearanceFrame.mbits``) and its silhouette
        observation (once per frame; a no-op for the same frame)."""
        self.set_observation(frame.obs)
        if self._frame is frame:
            return
        if frame.mbits.shape[1] != self.Q:
            raise ConfigError(f"appearance frame of {frame.mbits.shape[1]} parts, the body has {self.Q}")
        self.mbits = self.cuda.to_device(np.ascontiguousarray(frame.mbits))
        self._frame = frame

    def _spans(self, poses: np.ndarray):
        """The chain up to the row spans on the device: (P, ext (P, C, Q, 2, Hm), yr (P, C, Q, 2))."""
        from pfmocap.body._cuda_kernels import fk_kernel, posed_kernel, trig
        from pfmocap.render._cuda import extents_kernel, project_kernel

        cuda = self.cuda
        full = np.ascontiguousarray(self.body.skeleton.expand(np.asarray(poses, np.float64)))
        P = full.shape[0]
        C, V, Q, B = self.C, self.V, self.Q, self.n_bones
        cs = np.empty_like(full)
        sn = np.empty_like(full)
        trig(full, cs, sn)
        d_full, d_cs, d_sn = cuda.to_device(full), cuda.to_device(cs), cuda.to_device(sn)
        T_ = cuda.device_array((P, B, 4, 4))
        scratch = cuda.device_array((P, 3, 3))
        fk_kernel[_blocks(P), THREADS](d_full, d_cs, d_sn, *self.fk_tables, scratch, T_)
        wv = cuda.device_array((P, V, 3))
        posed_kernel[_blocks(P * V), THREADS](T_, self.verts, self.vbone, wv)
        K, dist, R, t, size = self.cam_arrays
        uvz = cuda.device_array((P, C, 3, V))
        project_kernel[_blocks(P * V), THREADS](wv, K, dist, R, t, uvz)
        sign = cuda.to_device(np.zeros((P, C, self.T + 1)))
        ext = cuda.device_array((P, C, Q, 2, self.Hm))
        yr = cuda.device_array((P, C, Q, 2), np.int64)
        extents_kernel[_blocks(P * C * Q), THREADS](uvz, self.part_ranges, *self.topo, size, self.near, sign, ext, yr)
        return P, ext, yr

    def errors(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, C) int64 errors against the observation of :meth:`set_observation`."""
        from pfmocap.observe._cuda_kernels import count_kernel, errors_kernel

        cuda = self.cuda
        C = self.C
        if len(poses) == 0:
            return np.zeros((0, C), np.int64)
        P, ext, yr = self._spans(poses)
        counts = cuda.to_device(np.zeros((P, C, 2), np.int64))
        count_kernel[_blocks(P * C * self.Hm), THREADS](ext, yr, self.cam_arrays[4], self.bits, counts)
        out = cuda.device_array((P, C), np.int64)
        errors_kernel[_blocks(P * C), THREADS](counts, self.count_fb, out)
        return out.copy_to_host()

    def terms(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, C, 2) int64 [e_S, c_A] against the frame of :meth:`set_appearance`
        (``pfmocap.observe.appearance.appearance_errors`` on the device)."""
        from pfmocap.observe.appearance._cuda_kernels import count_match_kernel, terms_kernel

        cuda = self.cuda
        C = self.C
        if len(poses) == 0:
            return np.zeros((0, C, 2), np.int64)
        P, ext, yr = self._spans(poses)
        counts = cuda.to_device(np.zeros((P, C, 3), np.int64))
        count_match_kernel[_blocks(P * C * self.Hm), THREADS](ext, yr, self.cam_arrays[4], self.bits, self.mbits,
                                                               counts)
        out = cuda.device_array((P, C, 2), np.int64)
        terms_kernel[_blocks(P * C), THREADS](counts, self.count_fb, out)
        return out.copy_to_host()
