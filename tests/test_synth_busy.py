"""The busy kitchen (a second person walks through the views) and the handled object in the hand."""

import numpy as np
import pytest

from pfmocap.io import load_session
from pfmocap.synth import raycast as rc
from pfmocap.synth.config import preset
from pfmocap.synth.generate import generate, plan
from pfmocap.synth.motions import _hand_point
from pfmocap.synth.render import make_view, render_view


@pytest.fixture(scope="module")
def busy(tmp_path_factory):
    cfg = preset("test", frames=6, fps=10.0, seed=3, bystander=True)
    return generate(tmp_path_factory.mktemp("busy") / "s", cfg), cfg


def test_object_moves_rigidly_with_the_hand():
    p = plan(preset("kitchen-reach", frames=150, fps=30.0))
    m = p.motion
    hand = _hand_point(m.joints)
    t = np.arange(len(hand)) / 30.0
    u = t % 4.0
    carried = (u >= 1.5) & (u < 2.8)
    assert carried.sum() > 20
    moved = np.linalg.norm(m.obj_pos[carried] - m.obj_pos[np.flatnonzero(carried)[0]], axis=1)
    assert moved.max() > 0.15                       # it travels ...
    # ... at a fixed distance from the hand (rigid grasp) unless it rests on the surface
    d = np.linalg.norm(hand[carried] - m.obj_pos[carried], axis=1)
    above = m.obj_pos[carried, 2] > p.scene.stage.surface_z + 1e-9
    assert np.ptp(d[above]) < 1e-6
    assert m.obj_pos[:, 2].min() >= p.scene.stage.surface_z - 1e-12   # never sinks into the table
    assert np.ptp(m.obj_yaw[carried]) > 0.05                          # it turns with the hand
    step = np.linalg.norm(np.diff(m.obj_pos, axis=0), axis=1)
    assert step.max() < 0.06                                          # no jumps (30 Hz)


def test_bystander_is_apart_and_crosses_a_view():
    p = plan(preset("kitchen-busy", frames=240, fps=30.0))
    other, mot = p.bystander
    assert not np.allclose(other.colors[2], p.subject.colors[2])
    gap = np.linalg.norm(mot.joints[:, None, :, :2] - p.motion.joints[:, :, None, :2], axis=-1).min()
    assert gap > 0.25
    # at some frame the bystander stands between camera C2 and the subject's chest
    cam = p.rig["C2"]
    c = cam.center
    chest = p.motion.joints[:, 12]
    pel = mot.joints[:, 0]
    seg = chest - c
    s = np.einsum("fk,fk->f", pel - c, seg) / np.einsum("fk,fk->f", seg, seg)
    closest = c + s[:, None] * seg
    dist = np.linalg.norm((closest - pel)[:, :2], axis=1)
    assert np.any((s > 0) & (s < 1) & (dist < 0.25))


def test_ground_truth_masks_are_the_subject_only(busy):
    out, cfg = busy
    s = load_session(out)
    p = plan(cfg)
    person = p.person()
    for f in (0, 5):
        for cam in s.rig:
            gt = s.read_gt_mask(cam.name, f)
            img = s.read_frame(cam.name, f)
            # reference render: only the subject's rows count as the person
            objs = p.objects(frames=[f])[0]
            view = make_view(cam)
            _, mask_all, _ = render_view(view, np.concatenate([person[f], objs, p.scene.static]),
                                         p.materials, p.scene.light, len(person[f]) + len(objs),
                                         np.zeros((0, rc.NCOL)), np.random.default_rng(0), 0.0)
            assert not np.any(gt & ~mask_all)
            assert img.shape[:2] == gt.shape
    # the bystander shows in the frames: more changed pixels than the subject's mask explains
    changed = 0
    for cam in s.rig:
        bg = s.read_background(cam.name)[0].astype(int)
        img = s.read_frame(cam.name, 0).astype(int)
        diff = np.abs(img - bg).max(axis=2) > 40
        changed += int((diff & ~s.read_gt_mask(cam.name, 0)).sum())
    assert changed > 150
