"""Overlay pictures of a tracked frame: model outline, foreground and blocked regions, joints."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pfmocap.render.pictures import draw_joints, overlay_silhouette, tile_images


def frame_overlays(tracker, frame: int, pose: np.ndarray, joints_world: np.ndarray) -> list[np.ndarray]:
    """One BGR overlay per camera.

    Parameters
    ----------
    tracker : Tracker (session, cameras, body, per-frame observations)
    pose : (D,) model-frame pose
    joints_world : (15, 3) world joints
    """
    masks = tracker.body.masks(pose, tracker.cams)
    obs = tracker.observation(frame)
    fg, block = obs.foreground, obs.blocking
    uv = tracker.session.rig.project(joints_world)  # (C, 15, 2)
    out = []
    for c, cam in enumerate(tracker.session.camera_names):
        img = tracker.session.read_frame(cam, frame)
        h, w = img.shape[:2]
        ov = overlay_silhouette(img, masks[c, :h, :w], foreground=fg[c, :h, :w], blocked=~block[c, :h, :w])
        out.append(draw_joints(ov, uv[c]))
    return out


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
