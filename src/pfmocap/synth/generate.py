"""``generate``: write a complete synthetic session folder (docs/session-format.md) with ground truth."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from pfmocap import _config
from pfmocap._gates import MIN_IMAGE_PX
from pfmocap.cameras import CameraRig, read_calibration, write_calibration_toml
from pfmocap.errors import ConfigError, OutputError, PfmocapError
from pfmocap.io import (
    write_background_png,
    write_frame_png,
    write_gt_mask_png,
    write_joints_csv,
    write_occluders_toml,
    write_session_toml,
    write_subject_toml,
)
from pfmocap.synth import raycast as rc
from pfmocap.synth.config import SynthConfig
from pfmocap.synth.motions import Motion, Stage, make_motion, walk
from pfmocap.synth.render import ViewRenderer, make_view
from pfmocap.synth.scenes import Material, Scene, make_rig, make_scene
from pfmocap.synth.subject import (
    JI,
    N_SUBJECT_MATERIALS,
    Subject,
    draw_subject,
    dress,
    eval_joints,
    rot,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Plan:
    """Everything of a session but the images: subject, scene, rig, motion (for tests and tools)."""

    config: SynthConfig
    subject: Subject
    scene: Scene
    rig: CameraRig
    motion: Motion
    materials: tuple
    bystander: tuple | None = None   # (Subject, Motion) of a second person, or None

    @cached_property
    def bystander_prims(self) -> np.ndarray:
        """The second person's primitives ``(F, Nb, NCOL)`` (materials after the scene's)."""
        sub, mot = self.bystander
        return dress(sub, mot.joints, material_base=len(self.materials) - N_SUBJECT_MATERIALS)

    @property
    def joints(self) -> np.ndarray:
        """Ground-truth joints ``(F, 15, 3)`` in session-format order."""
        return eval_joints(self.motion.joints)

    def person(self) -> np.ndarray:
        """The subject's primitives ``(F, Np, NCOL)``."""
        return dress(self.subject, self.motion.joints)

    def objects(self, frames=None, background: bool = False) -> np.ndarray:
        """Non-human dynamic primitives ``(F, No, NCOL)``: handled object, the door, then the
        second person (not the subject: never in the ground-truth masks).

        ``background=True``: the object at its first rest place, the door closed, nobody else.
        """
        F = len(self.motion.joints)
        frames = np.arange(F) if frames is None else np.atleast_1d(frames)
        rows = []
        m = self.motion
        t = frames / self.config.fps
        door = self.scene.door_prims(np.zeros_like(t) if background else t)
        for k, f in enumerate(frames):
            r = []
            if m.obj_pos is not None:
                half = 0.5 * np.asarray(m.obj_size)
                g = 0 if background else f
                pos = m.obj_pos[g]
                R = rot("z", 0.0 if m.obj_yaw is None else float(m.obj_yaw[g]))[0]
                r.append(rc.box(pos + np.array([0.0, 0.0, half[2]]), R, half, self.scene.object_material))
            r.extend(door[k])
            if self.bystander is not None and not background:
                r.extend(self.bystander_prims[f])
            rows.append(np.array(r).reshape(-1, rc.NCOL))
        return np.stack(rows)


def _subject_materials(scene: Scene, subject: Subject) -> tuple:
    mats = list(scene.materials)
    c = subject.colors
    mats[0] = Material(tuple(c[0]), "noise", 0.01, 0.04)
    mats[1] = Material(tuple(c[1]), "noise", 0.005, 0.15)
    mats[2] = Material(tuple(c[2]), "stripes" if subject.stripes else "noise",
                       subject.stripes or 0.03, 0.18 if subject.stripes else 0.08)
    mats[3] = Material(tuple(c[3]), "fabric", 0.05, 0.08)
    mats[4] = Material(tuple(c[4]), "plain")
    return tuple(mats)


def _clearance(subject: Subject, X, boxes) -> tuple[float, int]:
    """Smallest gap (m) between the subject's surface and any box, and that box's index."""
    if not boxes:
        return np.inf, -1
    prims = dress(subject, X[:: max(1, len(X) // 60)])
    pts, rad = [], []
    for p in prims.reshape(-1, rc.NCOL):
        if int(p[0]) == rc.CAPSULE:
            s = np.linspace(0, 1, 5)[:, None]
            pts.append(p[2:5] + s * (p[5:8] - p[2:5]))
            rad.append(np.full(5, p[8]))
        else:  # ellipsoid: its axis end points and the centre (radius of the inscribed parts)
            M = p[9:18].reshape(3, 3)
            A = np.linalg.inv(M)  # columns: semi-axes
            ax = np.concatenate([A.T, -A.T, np.zeros((1, 3))])
            pts.append(p[2:5] + ax)
            rad.append(np.r_[np.zeros(6), np.min(np.linalg.norm(A, axis=0))])
    P, r = np.concatenate(pts), np.concatenate(rad)
    gaps = [float(np.min(b.distance(P) - r)) for b in boxes]
    k = int(np.argmin(gaps))
    return gaps[k], k


def _shift(motion: Motion, d) -> Motion:
    d = np.array([d[0], d[1], 0.0])
    return Motion(motion.joints + d, None if motion.obj_pos is None else motion.obj_pos + d, motion.obj_size,
                  motion.obj_yaw)


def _place(subject: Subject, scene: Scene, motion: Motion, margin: float = 0.03) -> Motion:
    """Move the motion so the object rests on the table and the subject stays clear of the furniture."""
    st = scene.stage
    if motion.obj_pos is not None and st.surface_z > 0 and scene.tables:
        top = scene.tables[-1]
        fwd = np.array([np.cos(st.facing), np.sin(st.facing)])
        # bring the object 12 cm inside the table edge the subject faces
        edge = np.asarray(top.center[:2]) - fwd * top.half[1]
        inside = float((motion.obj_pos[0, :2] - edge) @ fwd)
        motion = _shift(motion, fwd * (0.12 - inside))
    for _ in range(20):
        gap, k = _clearance(subject, motion.joints, scene.furniture)
        if gap >= margin:
            return motion
        b = scene.furniture[k]
        away = motion.joints[:, JI["pelvis"], :2].mean(axis=0) - np.asarray(b.center[:2])
        away /= max(np.linalg.norm(away), 1e-9)
        motion = _shift(motion, away * (margin - gap + 0.01))
    log.warning("synth: the subject could not be kept clear of the furniture (gap %.3f m)", gap)
    return motion


def plan(config: SynthConfig, rng: np.random.Generator | None = None) -> Plan:
    """Draw subject, scene, rig and motion of ``config`` (no images).

    Without ``rng`` this is the plan that ``generate(out, config)`` renders.
    """
    rng = np.random.default_rng(config.seed).spawn(3)[0] if rng is None else rng
    r_sub, r_scene, r_rig, r_mot = rng.spawn(4)
    subject = draw_subject(r_sub, config.height or None, config.sex or None)
    if config.calibration:
        rig = read_calibration(config.calibration)
    else:
        rig = make_rig(config.rig, r_rig)
    if config.scale != 1.0:
        rig = rig.scaled(config.scale)
    scene = make_scene(config.scene, r_scene, config.motion if not config.bvh else "walk",
                       camera_centers=rig.centers)
    if config.bvh:
        from pfmocap.synth.bvh_motion import bvh_motion

        motion = bvh_motion(config.bvh, subject, config.fps, config.frames, scene.stage,
                            scale=config.bvh_scale, skip=config.bvh_skip)
        subject = motion.subject
        motion = motion.motion
    else:
        motion = make_motion(config.motion, subject, config.fps, config.frames, scene.stage, r_mot)
    motion = _place(subject, scene, motion)
    materials = _subject_materials(scene, subject)
    bystander = None
    if config.bystander:
        bystander, extra = _bystander(np.random.default_rng([config.seed, 7]), config, scene, subject)
        materials = materials + extra
    return Plan(config, subject, scene, rig, motion, materials, bystander)


#: where the second person walks: a loop between the subject's spot and the high camera C2
#: of the humaneva rig (crosses its line of sight to the subject), clear of the furniture
BYSTANDER_STAGE = Stage((-1.05, 1.05), 0.6, 0.0, 0.0)


def _bystander(rng, config: SynthConfig, scene: Scene, subject: Subject):
    """A second person (own proportions, other clothes, own walk) and their 5 materials."""
    other = draw_subject(rng)
    c = other.colors.copy()
    for k in (2, 3):  # shirt and trousers clearly unlike the subject's (hue-rotated, other brightness)
        if np.linalg.norm(c[k] - subject.colors[k]) < 0.35:
            c[k] = np.clip(np.roll(subject.colors[k], 1) * 0.8 + 0.1, 0, 1)
    other = Subject(other.height, other.sex, other.offsets, other.radii, c, other.stripes, other.ankle_height)
    t = np.arange(config.frames) / float(config.fps)
    mot = walk(other, t, BYSTANDER_STAGE, rng)
    mot = _place(other, scene, mot)
    mats = _subject_materials(scene, other)[:N_SUBJECT_MATERIALS]
    return (other, mot), tuple(mats)


def table_polygons(plan: Plan) -> list[dict]:
    """Occluder regions: per camera the convex hull of the projected table boxes, cut to the image."""
    out = []
    if not plan.scene.tables:
        return out
    X = np.concatenate([b.corners() for b in plan.scene.tables])
    for cam in plan.rig:
        uv, z = cam.project_with_depth(X)
        if np.any(z <= 0) or not np.all(np.isfinite(uv)):
            log.info("synth: table partly behind camera %s, no occluder region", cam.name)
            continue
        hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2)
        w, h = cam.size
        img = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float32)
        area, inter = cv2.intersectConvexConvex(hull, img)
        if area > 1.0 and inter is not None and len(inter) >= 3:
            out.append({"camera": cam.name, "label": "table", "polygon": inter.reshape(-1, 2).astype(float)})
    return out


#: What a synthesized session folder holds (deleted first when it is overwritten).
SESSION_PARTS = ("frames", "videos", "background", "groundtruth", "cache", "session.toml", "calibration.toml",
                 "occluders.toml", "init_joints.csv", "subject.toml", "synth.toml")


def holds_session(out_dir, config: SynthConfig | None = None) -> bool:
    """True when ``out_dir`` holds a complete synthesized session (of ``config``, if given).

    ``synth.toml`` is written last, so an interrupted ``generate`` is not complete.
    """
    p = Path(out_dir) / "synth.toml"
    if not p.is_file():
        return False
    if config is None:
        return True
    try:
        return _config.load_config(SynthConfig, p) == config
    except PfmocapError:
        return False


def _prepare_out(out: Path, overwrite: bool) -> None:
    """Refuse a non-empty OUT unless it holds a session and ``overwrite``; then delete that session."""
    import shutil

    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: is a file, not a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{out}: cannot create the folder: {parent} is a file")
            break
    try:
        content = sorted(out.iterdir()) if out.exists() else []
    except OSError as exc:
        raise OutputError(f"{out}: cannot read the folder: {exc.strerror or exc}") from None
    if content:
        names = {c.name for c in content}
        if not names & {"session.toml", "synth.toml"}:
            raise OutputError(f"{out}: the folder is not empty and holds no session; choose a new or empty folder")
        if not overwrite:
            raise OutputError(f"{out}: already holds a session; pass --overwrite to replace it "
                              "(its frames, plates, ground truth and caches are deleted first)")
        try:
            for c in content:
                if c.name in SESSION_PARTS:
                    shutil.rmtree(c) if c.is_dir() and not c.is_symlink() else c.unlink()
        except OSError as exc:
            raise OutputError(f"{out}: cannot delete the old session: {exc.strerror or exc}") from None
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the folder: {exc.strerror or exc}") from None


def generate(out_dir, config: SynthConfig | None = None, rng: np.random.Generator | None = None,
             progress: bool = False, overwrite: bool = False) -> Path:
    """Render the session of ``config`` into the folder ``out_dir`` and return its path.

    Writes session.toml, calibration.toml, frames/, background/, occluders.toml (kitchen),
    init_joints.csv, subject.toml, groundtruth/joints.csv, groundtruth/masks/ and, last,
    synth.toml (the resolved config: the session is complete). ``rng`` defaults to
    ``numpy.random.default_rng(config.seed)``. A folder that already holds a session is
    refused unless ``overwrite`` (the old session is then deleted first, so no old frame
    stays behind); a non-empty folder without a session is always refused.
    """
    config = SynthConfig() if config is None else config
    if not isinstance(config, SynthConfig):
        raise ConfigError(f"synth: config must be a SynthConfig, got {type(config).__name__}")
    out = Path(out_dir)
    rng = np.random.default_rng(config.seed) if rng is None else rng
    r_plan, r_noise, r_init = rng.spawn(3)
    p = plan(config, r_plan)
    small = [f"{c.name} {c.size[0]}x{c.size[1]}" for c in p.rig if min(c.size) < MIN_IMAGE_PX]
    if small:
        raise ConfigError(f"synth: scale {config.scale:g} gives images too small to track ({', '.join(small[:3])} px; "
                          f"need >= {MIN_IMAGE_PX} px a side)")
    _prepare_out(out, overwrite)
    F = config.frames
    write_session_toml(out, config.fps, "z", 0, F)
    write_calibration_toml(out / "calibration.toml", p.rig)
    write_subject_toml(out / "subject.toml", {"height_m": round(float(p.subject.height), 4), "sex": p.subject.sex})
    gt = p.joints
    write_joints_csv(out / "groundtruth" / "joints.csv", np.arange(F), gt)
    init = gt[:1] + r_init.normal(0.0, config.init_noise, gt[:1].shape)
    write_joints_csv(out / "init_joints.csv", np.arange(1), init)
    regions = table_polygons(p)
    if regions:
        write_occluders_toml(out / "occluders.toml", regions)
    shadow_px = config.shadow_px / config.scale
    renderers = [ViewRenderer(make_view(cam), p.scene.static, p.materials, p.scene.light, shadow_px) for cam in p.rig]
    bg = p.objects(background=True)[0]
    bg_casters = bg[: 1 if p.motion.obj_pos is not None else 0]
    for vr in renderers:
        name = vr.view.camera.name
        for k in range(config.backgrounds):
            img, _, _ = vr.render(bg, 0, bg_casters, r_noise, config.noise)
            write_background_png(out, name, img, None if config.backgrounds == 1 else k)
    person = p.person()
    objs = p.objects()
    n_obj = 1 if p.motion.obj_pos is not None else 0
    from pfmocap._progress import progress_bar

    frames = progress_bar(range(F), progress, desc="synth", unit="frame")
    t0 = time.perf_counter()
    for f in frames:
        dyn = np.concatenate([person[f], objs[f]])
        casters = dyn[: len(person[f]) + n_obj]
        if p.bystander is not None:
            casters = np.concatenate([casters, p.bystander_prims[f]])
        for vr in renderers:
            name = vr.view.camera.name
            img, mask, _ = vr.render(dyn, len(person[f]), casters, r_noise, config.noise)
            write_frame_png(out, name, f, img)
            write_gt_mask_png(out, name, f, mask)
    _config.write_toml(out / "synth.toml", config, header="pfmocap synth: the resolved configuration")
    dt = time.perf_counter() - t0
    log.info("synth: %d frames x %d cameras in %.1f s (%.3f s per camera-frame)", F, len(p.rig), dt,
             dt / (F * len(p.rig)))
    return out
