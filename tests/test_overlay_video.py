"""Overlay videos: OUT/overlay_<cam>.mp4 per camera (track --overlay-video, viz video), and the
mp4 writer."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from pfmocap.cli import main
from pfmocap.errors import PfmocapError
from pfmocap.io.video import VideoWriter

N_FRAMES = 3


def _read_video(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return frames, fps


def test_video_writer_roundtrip_and_refusals(tmp_path):
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), (9, 9), 3)
    p = tmp_path / "v" / "a.mp4"
    with VideoWriter(p, fps=12.0) as vw:
        for k in range(4):
            vw.write(np.roll(base, 4 * k, axis=1))
    frames, fps = _read_video(p)
    assert len(frames) == 4 and frames[0].shape == (48, 64, 3) and fps == pytest.approx(12.0)
    # lossy but close: the decoded frame k is nearer to frame k than to frame k+1
    err = [np.abs(frames[k].astype(int) - np.roll(base, 4 * k, axis=1)).mean() for k in range(4)]
    assert max(err) < 12 and max(err) < np.abs(frames[1].astype(int) - base).mean()
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.mp4"]  # no temporary left
    q = tmp_path / "b.mp4"
    with pytest.raises(PfmocapError, match="frame 1 is 32x48"), VideoWriter(q, fps=10.0) as vw:
        vw.write(base)
        vw.write(base[:, :32])
    assert not q.exists() and not list(tmp_path.glob(".b*"))  # an aborted video leaves nothing
    with pytest.raises(PfmocapError, match="frame rate"):
        VideoWriter(q, fps=0)
    with VideoWriter(q, fps=10.0) as vw:  # odd sizes: padded to even, never cropped
        vw.write(base[:47, :63])
    frames, _ = _read_video(q)
    assert frames[0].shape == (48, 64, 3) and vw.size == (64, 48)


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("video")
    session = root / "s"
    generate(session, preset("test", scene="lab", motion="walk", frames=N_FRAMES, fps=10.0, seed=2,
                             backgrounds=1))
    out = root / "out"
    res = CliRunner().invoke(main, ["track", str(session), "-o", str(out), "--budget", "80",
                                    "--no-progress", "--overlay-video"])
    assert res.exit_code == 0, res.output
    return session, out, res.output


def test_track_overlay_video_per_camera(tracked):
    from pfmocap.io.session import load_session
    from pfmocap.tracking.overlays import overlay_video_path

    session, out, output = tracked
    s = load_session(session)
    assert "overlay videos:" in output
    for cam in s.camera_names:
        p = overlay_video_path(out, cam)
        assert p.is_file() and str(p) in output
        frames, fps = _read_video(p)
        w, h = s.image_size(cam)  # odd sizes get one black row / column (MPEG-4 wants even ones)
        assert len(frames) == N_FRAMES and frames[0].shape == (h + h % 2, w + w % 2, 3)
        assert fps == pytest.approx(s.fps)
        # the picture is the camera image with the overlay: close to the frame, and with the
        # model's green outline (pure-green pixels the synthetic frame does not have)
        img = s.read_frame(cam, 0).astype(int)
        v = frames[0][:h, :w].astype(int)
        assert np.abs(v - img).mean() < 25
        green = (v[..., 1] > 180) & (v[..., 0] < 90) & (v[..., 2] < 90)
        green0 = (img[..., 1] > 180) & (img[..., 0] < 90) & (img[..., 2] < 90)
        assert green.sum() > 20 and green.sum() > 5 * green0.sum()


def test_viz_video_rewrites_from_out(tracked, tmp_path):
    session, out, _ = tracked
    for p in out.glob("overlay_*.mp4"):
        p.unlink()
    res = CliRunner().invoke(main, ["viz", "video", str(out), "--no-progress", "--fps", "5"])
    assert res.exit_code == 0, res.output
    videos = sorted(out.glob("overlay_*.mp4"))
    assert len(videos) == len(res.output.split()) >= 2
    frames, fps = _read_video(videos[0])
    assert len(frames) == N_FRAMES and fps == pytest.approx(5.0)
    # an interrupted run: joints.csv one row short of pose.csv -> the frames in both
    jc = out / "joints.csv"
    lines = jc.read_text().splitlines(keepends=True)
    jc.write_text("".join(lines[:-1]))
    res = CliRunner().invoke(main, ["viz", "video", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert len(_read_video(videos[0])[0]) == N_FRAMES - 1
    # not a track output: one line, no traceback
    (tmp_path / "empty").mkdir()
    res = CliRunner().invoke(main, ["viz", "video", str(tmp_path / "empty"), "--session", str(session)])
    assert res.exit_code != 0 and "not a pfmocap track output" in res.output
    assert "Traceback" not in res.output
