"""Overlay pictures and videos of tracked frames: model outline, foreground and blocked regions,
joints, on the camera images.

- :func:`write_overlays`: ``OUT/overlays/<cam>_NNNNNN.png`` and a tiled ``OUT/overlay_NNNNNN.png``
  (written by the tracker at the end of a run).
- :func:`write_overlay_videos`: ``OUT/overlay_<cam>.mp4`` per camera, every frame in OUT, from
  OUT alone (run.toml, state.npz, pose.csv) and the session: after ``pfmocap track
  --overlay-video`` or later by ``pfmocap viz video OUT``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from pfmocap.render.pictures import draw_joints, overlay_silhouette, tile_images

log = logging.getLogger(__name__)


def draw_overlays(session, frame: int, model_masks, foreground, blocking, joints_world,
                  label: bool = False) -> list[np.ndarray]:
    """One BGR overlay per camera of ``session`` at ``frame``.

    Parameters
    ----------
    model_masks : (C, H, W) bool projected body model (padded to the largest camera)
    foreground : (C, H, W) bool observed foreground (padded)
    blocking : (C, H, W) bool, True where a pixel counts (padded)
    joints_world : (15, 3) world joints
    label : write the camera name and frame number into the top-left corner
    """
    uv = session.rig.project(joints_world)  # (C, 15, 2)
    out = []
    for c, cam in enumerate(session.camera_names):
        img = session.read_frame(cam, frame)
        h, w = img.shape[:2]
        ov = overlay_silhouette(img, model_masks[c, :h, :w], foreground=foreground[c, :h, :w],
                                blocked=~blocking[c, :h, :w])
        ov = draw_joints(ov, uv[c], radius=max(3, round(h / 300)))
        if label:
            s = h / 700.0
            cv2.putText(ov, f"{cam}  frame {frame}", (round(10 * s), round(30 * s)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.8 * s, (255, 255, 255), max(1, round(2 * s)), cv2.LINE_AA)
        out.append(ov)
    return out


def frame_overlays(tracker, frame: int, pose: np.ndarray, joints_world: np.ndarray) -> list[np.ndarray]:
    """One BGR overlay per camera.

    Parameters
    ----------
    tracker : Tracker (session, cameras, body, per-frame observations)
    pose : (D,) model-frame pose
    joints_world : (15, 3) world joints
    """
    obs = tracker.observation(frame)
    return draw_overlays(tracker.session, frame, tracker.body.masks(pose, tracker.cams), obs.foreground,
                         obs.blocking, joints_world)


def write_overlays(tracker, frame: int, pose, joints_world) -> Path:
    """Write ``OUT/overlays/<cam>_NNNNNN.png`` per camera and a tiled ``overlay_NNNNNN.png``."""
    d = Path(tracker.out) / "overlays"
    d.mkdir(parents=True, exist_ok=True)
    images = frame_overlays(tracker, frame, pose, joints_world)
    names = tracker.session.camera_names
    for cam, im in zip(names, images):
        cv2.imwrite(str(d / f"{cam}_{frame:06d}.png"), im)
    tiled = Path(tracker.out) / f"overlay_{frame:06d}.png"
    cv2.imwrite(str(tiled), tile_images(images, columns=2 if len(images) <= 4 else 3, labels=names))
    return tiled


def overlay_video_path(out_dir, cam: str) -> Path:
    """``OUT/overlay_<cam>.mp4``."""
    return Path(out_dir) / f"overlay_{cam}.mp4"


def write_overlay_videos(session, out_dir, progress: bool = True, fps: float | None = None) -> list[Path]:
    """Write ``OUT/overlay_<cam>.mp4`` for every camera: each frame in OUT (pose.csv) with the
    tracked model's outline (green), the foreground masks (blue tint), the blocked regions (red
    tint) and the joints (yellow), labelled with camera and frame.

    Everything comes from OUT (run.toml: the configuration; state.npz: the body size;
    pose.csv / joints.csv: the frames) and ``session`` (images, calibration, the cached masks).

    Parameters
    ----------
    session : pfmocap.io.session.Session, the session OUT was tracked from
    out_dir : a ``pfmocap track`` output folder
    fps : frame rate of the videos (default: the session's)

    Returns
    -------
    The video paths, in camera order.
    """
    from pfmocap._progress import progress_bar
    from pfmocap.body.skeleton import make_skeleton
    from pfmocap.errors import OutputError, SessionError
    from pfmocap.io.video import VideoWriter
    from pfmocap.tracking.frames import ObservationSource, model_cameras, world_to_model
    from pfmocap.tracking.output import read_tracked_run
    from pfmocap.tracking.scoring import BodyModel

    out = Path(out_dir)
    try:
        tracked = read_tracked_run(out, need_joints=False)
    except OutputError as exc:
        raise SessionError(str(exc).removeprefix(f"{out}: "), out) from None
    cfg, size, table, joints = tracked.config, tracked.size, tracked.poses, tracked.joints
    rows = [(int(i), int(j)) for i, j in tracked.rows]
    missing = sorted(set(table.frames.tolist()) - set(np.asarray(session.frame_indices).tolist()))
    if missing:
        raise SessionError(f"frame {missing[0]} of pose.csv is not in session {session.root}", out / "pose.csv")
    body = BodyModel.build(make_skeleton(cfg.dof), size)
    cams = model_cameras(session.rig, world_to_model(session.up))
    source = ObservationSource(session, cfg.masks, cfg.segment)
    paths = [overlay_video_path(out, cam) for cam in session.camera_names]
    writers = [VideoWriter(p, fps or session.fps) for p in paths]
    try:
        bar = progress_bar(rows, progress, desc="overlay video", unit="frame")
        for i, j in bar:
            f = int(table.frames[i])
            images = draw_overlays(session, f, body.masks(table.poses[i], cams), source.foreground(f),
                                   source.blocking.mask, joints.positions[j], label=True)
            for vw, im in zip(writers, images):
                vw.write(im)
        bar.close()
    except BaseException:
        for vw in writers:
            vw.abort()
        raise
    for vw in writers:
        vw.close()
    log.info("%d overlay videos of %d frames in %s", len(paths), len(rows), out)
    return paths
