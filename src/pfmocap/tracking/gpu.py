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

from pfmocap.body.skeleton import N_FULL_DOF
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
        self._buf = None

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

    def _scratch(self, P: int) -> dict:
        """The chain's device arrays for P poses: views of buffers kept between calls, grown (to
        at least twice their size) when P exceeds them. Allocating them (~200 MB for 571 poses of
        4 cameras) and uploading the (P, C, T + 1) zeros of the triangle signs on every call moved
        more data than the poses; ``sign[..., T]`` is never written by the kernels (the parts'
        triangle rows are < T), so the zeros are uploaded once per buffer."""
        cuda = self.cuda
        buf = self._buf
        if buf is None or buf["cap"] < P:
            cap = max(P, 2 * buf["cap"]) if buf is not None else P
            C, V, Q, B = self.C, self.V, self.Q, self.n_bones
            buf = self._buf = {
                "cap": cap,
                "full": cuda.device_array((cap, N_FULL_DOF)), "cs": cuda.device_array((cap, N_FULL_DOF)),
                "sn": cuda.device_array((cap, N_FULL_DOF)), "T": cuda.device_array((cap, B, 4, 4)),
                "scratch": cuda.device_array((cap, 3, 3)), "wv": cuda.device_array((cap, V, 3)),
                "uvz": cuda.device_array((cap, C, 3, V)), "sign": cuda.to_device(np.zeros((cap, C, self.T + 1))),
                "ext": cuda.device_array((cap, C, Q, 2, self.Hm)), "yr": cuda.device_array((cap, C, Q, 2), np.int64),
            }
        return {k: (v if k == "cap" else v[:P]) for k, v in buf.items()}

    def _spans(self, poses: np.ndarray):
        """The chain up to the row spans on the device: (P, ext (P, C, Q, 2, Hm), yr (P, C, Q, 2))."""
        from pfmocap.body._cuda_kernels import fk_kernel, posed_kernel, trig
        from pfmocap.render._cuda import extents_kernel, project_kernel

        full = np.ascontiguousarray(self.body.skeleton.expand(np.asarray(poses, np.float64)))
        P = full.shape[0]
        cs = np.empty_like(full)
        sn = np.empty_like(full)
        trig(full, cs, sn)
        b = self._scratch(P)
        b["full"].copy_to_device(full)
        b["cs"].copy_to_device(cs)
        b["sn"].copy_to_device(sn)
        fk_kernel[_blocks(P), THREADS](b["full"], b["cs"], b["sn"], *self.fk_tables, b["scratch"], b["T"])
        V = self.V
        posed_kernel[_blocks(P * V), THREADS](b["T"], self.verts, self.vbone, b["wv"])
        K, dist, R, t, size = self.cam_arrays
        project_kernel[_blocks(P * V), THREADS](b["wv"], K, dist, R, t, b["uvz"])
        extents_kernel[_blocks(P * self.C * self.Q), THREADS](b["uvz"], self.part_ranges, *self.topo, size, self.near,
                                                               b["sign"], b["ext"], b["yr"])
        return P, b["ext"], b["yr"]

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
