"""Run under NUMBA_ENABLE_CUDASIM=1 (tests/test_gpu_sim.py): the CUDA backend on numba's CUDA
simulator vs the CPU path, on tiny inputs. Prints one JSON line; exits non-zero on a mismatch."""

import json
import os
import sys

import numpy as np


def main() -> int:
    assert os.environ.get("NUMBA_ENABLE_CUDASIM") == "1", "run with NUMBA_ENABLE_CUDASIM=1"
    from numba import cuda

    from pfmocap.body import BodySize, make_skeleton
    from pfmocap.body.kinematics import forward_kinematics
    from pfmocap.observe import ObservationFrame
    from pfmocap.render.synthetic import ring_rig
    from pfmocap.tracking.gpu import CudaLikelihood, cuda_available
    from pfmocap.tracking.scoring import BodyModel, SilhouetteScore

    assert cuda_available()
    sk = make_skeleton("reduced")
    body = BodyModel.build(sk, BodySize.from_height(1.7))
    rng = np.random.default_rng(int(sys.argv[1]) if len(sys.argv) > 1 else 0)
    W, H = 44, 34
    cams = ring_rig(2, radius=3.7, height=1.4, size=(W, H), focal=38.0, rng=rng)
    base = np.array(sk.default, float)
    std = np.asarray(sk.std_per_frame(25.0))
    poses = np.clip(base + rng.normal(0, 4 * std, (3, len(base))), sk.lower, sk.upper)
    poses[:, :3] += rng.normal(0, 0.1, (3, 3))
    truth = poses[:1] + rng.normal(0, 2 * std, (1, len(base)))
    fg = body.masks(truth[0], cams)
    fg[:, ::5, ::3] ^= True  # clutter
    block = np.ones_like(fg)
    block[0, 10:20, 5:25] = False
    report = {}
    for scale in (1, 2):
        obs = ObservationFrame.build(fg, block, scale=scale)
        cpu = SilhouetteScore(body, cams, obs).per_camera(poses)
        g = CudaLikelihood(body, cams.scaled(scale), 0.05)
        g.set_observation(obs)
        first = g.errors(poses[:1])  # device buffers for one pose, then grown, then reused (stale)
        gpu = g.errors(poses)
        again = g.errors(poses[::-1][:2])
        reuse = bool(np.array_equal(first, cpu[:1]) and np.array_equal(again, cpu[::-1][:2]))
        report[f"scale{scale}"] = {"cpu": cpu.tolist(), "gpu": gpu.tolist(), "reuse": reuse}
        if not np.array_equal(cpu, gpu) or not reuse:
            print(json.dumps(report))
            return 1
    # the colour score's terms [e_S, c_A] (AppearanceScore with engine.device = "cuda")
    from pfmocap.observe.appearance import AppearanceFrame
    from pfmocap.tracking.config import EngineConfig
    from pfmocap.tracking.scoring import AppearanceScore

    Q = body.mesh.part_ranges.shape[0]
    pb = rng.integers(0, 2**Q, fg.shape).astype(np.uint64) & rng.integers(0, 2**Q, fg.shape).astype(np.uint64)
    for scale in (1, 2):
        frame = AppearanceFrame.build(fg, block, pb, Q, scale)
        cpu = AppearanceScore(body, cams, frame).terms_per_camera(poses)
        score = AppearanceScore(body, cams, frame, engine=EngineConfig(device="cuda"))
        gpu = score.terms_per_camera(poses, moving=np.arange(3))
        again = score.terms_per_camera(poses[1:], moving=np.arange(3))  # the kept device buffers again
        reuse = bool(np.array_equal(again, cpu[1:]))
        report[f"appearance{scale}"] = {"cpu": cpu.tolist(), "gpu": gpu.tolist(), "reuse": reuse}
        if not np.array_equal(cpu, gpu) or score.incremental_calls or not reuse:
            print(json.dumps(report))
            return 1
    # the stages themselves, bit for bit: transforms and posed vertices
    from pfmocap.body._cuda_kernels import fk_kernel, posed_kernel, trig
    from pfmocap.body.kinematics import _kernel_tables, _per_variant

    full = np.ascontiguousarray(sk.expand(poses))
    cs, sn = np.empty_like(full), np.empty_like(full)
    trig(full, cs, sn)
    tabs = [np.asarray(body.size.offsets, np.float64), *_per_variant(_kernel_tables, sk)]
    T = cuda.device_array((3, sk.n_bones, 4, 4))
    fk_kernel[1, 32](cuda.to_device(full), cuda.to_device(cs), cuda.to_device(sn), *[cuda.to_device(a) for a in tabs],
                     cuda.device_array((3, 3, 3)), T)
    Th = T.copy_to_host()
    same_fk = bool(np.array_equal(Th, forward_kinematics(sk, body.size, poses)))
    wv = cuda.device_array((3, body.mesh.n_vertices, 3))
    posed_kernel[-(-3 * body.mesh.n_vertices // 128), 128](T, cuda.to_device(np.asarray(body.mesh.vertices)),
                                                          cuda.to_device(np.asarray(body.mesh.vertex_bone)), wv)
    same_v = bool(np.array_equal(wv.copy_to_host(), body.vertices(poses)))
    report.update(fk_bitwise=same_fk, vertices_bitwise=same_v)
    print(json.dumps(report))
    return 0 if (same_fk and same_v) else 1


if __name__ == "__main__":
    sys.exit(main())
