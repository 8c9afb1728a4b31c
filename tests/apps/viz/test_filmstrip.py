"""Quick looks: foot speed against a hand computation, the poses a filmstrip shows, the filmstrip PNG
with keyframes marked, the animation's frame count, and where keyframes come from."""

import json

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from nemf_apps.viz import filmstrip as fs
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton
from tests.data.corpus import walker

FPS = 30.0


def _sliding_foot(frames: int, up_axis: str) -> Motion:
    """Hips with a foot 80 cm below and a toe 12 cm ahead, unrotated; the root moves x = 50 t^2 cm
    (speed t m/s), bobs along the up axis (ignored by a horizontal speed) and drifts 20 cm/s sideways."""
    up = {"y": 1, "z": 2}[up_axis]
    side = {"y": 2, "z": 1}[up_axis]
    down, ahead = np.zeros(3), np.zeros(3)
    down[up], ahead[side] = -80.0, 12.0
    sk = Skeleton(
        ("Hips", "Foot_L", "Toes_L"), (-1, 0, 1), np.stack([np.zeros(3), down, ahead]), up_axis=up_axis
    )
    t = np.arange(frames) / FPS
    root = np.zeros((frames, 3))
    root[:, 0] = 50 * t**2
    root[:, side] = 20 * t
    root[:, up] = 90 + 5 * np.sin(2 * np.pi * t)
    q = np.zeros((frames, 3, 4))
    q[..., 0] = 1.0
    return Motion(sk, q, root, FPS)


@pytest.mark.parametrize("up_axis", ["y", "z"])
def test_foot_speed_is_the_horizontal_speed_in_metres_per_second(up_axis):
    names, speed = fs.foot_speed(_sliding_foot(31, up_axis))
    assert names == ["Foot_L", "Toes_L"]
    t = np.arange(31) / FPS
    by_hand = np.hypot(t, 0.2)  # d/dt of 0.5 t^2 m is t; 0.2 m/s sideways; the bob is vertical
    by_hand[0] = np.hypot(0.5 * (1 / FPS) ** 2 * FPS, 0.2)  # one-sided at the ends
    by_hand[-1] = np.hypot(0.5 * (t[-1] ** 2 - t[-2] ** 2) * FPS, 0.2)
    for j in range(2):
        np.testing.assert_allclose(speed[:, j], by_hand, atol=1e-9)


def test_the_foot_joints_are_the_ankles_and_toes_by_name():
    sk = walker(10, seed=0).skeleton
    assert [sk.names[j] for j in fs.foot_joints(sk)] == ["Foot_L", "Toes_L", "Foot_R", "Toes_R"]


def test_a_skeleton_without_feet_is_refused():
    sk = Skeleton(("Hips", "Spine"), (-1, 0), np.array([[0, 0, 0], [0, 10, 0]], float))
    with pytest.raises(ValueError, match="no foot joints"):
        fs.foot_joints(sk)


def test_the_filmstrip_shows_evenly_spaced_poses():
    assert fs.pose_frames(90, 4) == [0, 30, 59, 89]
    assert fs.pose_frames(3, 8) == [0, 1, 2]


def test_every_key_is_among_the_poses_and_the_count_stays():
    frames = fs.pose_frames(90, 8, keys=[0, 30, 45, 89])
    assert len(frames) == 8 and {0, 30, 45, 89} <= set(frames)
    assert frames == sorted(frames)
    assert fs.pose_frames(90, 3, keys=[0, 10, 20, 30, 89]) == [0, 20, 89]  # more keys than poses


def _pixels_near(path, colour: str, tol: float = 0.06) -> int:
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=float) / 255
    return int((np.abs(rgb - to_rgb(colour)).max(axis=-1) < tol).sum())


def test_the_filmstrip_png_is_drawn_and_marks_the_keys(tmp_path):
    motion = walker(90, seed=5)
    keyed = fs.write_filmstrip(motion, tmp_path / "keys.png", poses=6, keys=[0, 45])
    plain = fs.write_filmstrip(motion, tmp_path / "plain.png", poses=6)
    assert {0, 45} <= set(keyed) and len(plain) == 6
    rgb = np.asarray(Image.open(tmp_path / "plain.png").convert("RGB"), dtype=float)
    assert rgb.std() > 10  # not blank
    assert _pixels_near(tmp_path / "plain.png", fs.POSE_COLOUR) > 200  # the stick figures
    assert _pixels_near(tmp_path / "plain.png", fs.FOOT_COLOURS[0]) > 100  # a foot-speed line
    assert _pixels_near(tmp_path / "plain.png", fs.KEY_COLOUR) == 0
    assert _pixels_near(tmp_path / "keys.png", fs.KEY_COLOUR) > 200  # keyed poses and lines


def test_the_placeholder_root_is_not_drawn():
    view = fs.side_view(walker(40, seed=6))  # the raw layout: a static joint_Root above the hips
    assert view.positions.shape[1] == 11 + 3  # 11 joints without joint_Root, 3 End Sites
    assert view.project(0)[0, 1] > 0.8  # the first point is the hips, 0.9 m up


def test_the_side_view_looks_across_the_walk():
    motion = walker(60, seed=7)
    view = fs.side_view(motion)
    travel = view.project(59)[0, 0] - view.project(0)[0, 0]
    assert travel == pytest.approx(1.2 * 59 / 30, rel=1e-3)  # the whole walk, along the view


def test_the_gif_has_one_frame_per_step(tmp_path):
    motion = walker(40, seed=8)  # 30 fps, animated at 15 fps: every second frame
    assert fs.animation_frames(40, 30.0, 15.0) == list(range(0, 40, 2))
    n = fs.write_animation(motion, tmp_path / "clip.gif", animation_fps=15.0, keys=[10])
    with Image.open(tmp_path / "clip.gif") as gif:
        assert n == gif.n_frames == 20


def test_an_mp4_without_ffmpeg_is_refused(monkeypatch):
    monkeypatch.setattr(fs.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="ffmpeg"):
        fs.check_mp4()


def test_keys_come_as_frames_or_from_a_keyframe_document(tmp_path):
    assert fs.parse_keys("0, 30,60", 30.0) == [0, 30, 60]
    doc = tmp_path / "keys.json"
    doc.write_text(json.dumps({"fps": 60, "keyframes": [{"frame": 0}, {"frame": 61}, {"frame": 120}]}))
    assert fs.parse_keys(str(doc), 30.0) == [0, 30, 60]  # the document's 60 fps frames at 30 fps
    with pytest.raises(ValueError, match="--keys"):
        fs.parse_keys("a,b", 30.0)


def test_a_keyframe_document_is_drawn_as_the_fill_of_its_keys():
    from nemf_core.io import keyframes as kfio

    motion = walker(31, seed=9)
    from nemf_core.motion.ops import drop_root

    motion = drop_root(motion)
    kf = kfio.from_dict(kfio.document_of(motion, [0, 30]), None)
    filled = fs.keyframe_motion(kf)
    assert filled.num_frames == 31
    np.testing.assert_allclose(filled.root_positions[[0, 30]], motion.root_positions[[0, 30]], atol=1e-6)
    np.testing.assert_allclose(
        filled.root_positions[15], motion.root_positions[[0, 30]].mean(axis=0), atol=1e-6
    )  # LERP halfway
