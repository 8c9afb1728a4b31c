"""Quick looks at a motion: a filmstrip (evenly spaced poses as stick figures side by side, keyframes in
another colour, frame numbers under each pose) above a plot of foot speed over time, and an animated
stick figure (GIF through Pillow, MP4 through ffmpeg).

Everything is drawn in a side view: the vertical axis is the skeleton's up axis, the horizontal one the
direction the root travels over the motion (or, for a motion that stays in place, the direction it faces
at its first frame, seen from its side). Lengths are in metres, speeds in metres per second. Foot joints
are found by name as the ``generic`` dataset adapter finds contact joints (toe, foot, ankle; the Bandai
skeleton's ``Foot_*`` and ``Toes_*``).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_POSES = 8
DEFAULT_ANIMATION_FPS = 15.0
POSE_COLOUR = "0.25"
KEY_COLOUR = "tab:red"
FOOT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:cyan", "tab:olive")
"""Foot-speed lines: the tab10 colours less red (keys) and the greys (poses)."""
MIN_TRAVEL = 0.3
"""Metres: a root that travels less than this is "in place", and the view is from its side instead."""
ANIMATION_WIDTH = 3.0
"""Metres of floor the animation shows around the root."""


@dataclass(frozen=True)
class SideView:
    """World positions (T, P, 3) in metres (joints, then End Sites) seen from the side: ``horizontal``
    (3,) and ``up`` (3,) unit vectors; ``edges`` (parent point, child point) pairs to draw."""

    positions: np.ndarray
    horizontal: np.ndarray
    up: np.ndarray
    edges: list[tuple[int, int]]

    def project(self, frame: int) -> np.ndarray:
        """(P, 2) the points of one frame as (along the view's horizontal, height) in metres."""
        p = self.positions[frame]
        return np.stack([p @ self.horizontal, p @ self.up], axis=-1)


def up_vector(up_axis: str) -> np.ndarray:
    """(3,) the unit vector of a skeleton's up axis (``"y"`` or ``"z"``)."""
    return np.eye(3)[{"y": 1, "z": 2}[up_axis]]


def horizontal(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(..., 3) vectors with their component along ``up`` (3,) removed."""
    return v - (v @ up)[..., None] * up


def foot_joints(skeleton) -> list[int]:
    """Indices of the foot joints: the contact joints that the ``generic`` adapter finds by name (toe,
    foot, ankle), in skeleton order. ValueError when the skeleton has none."""
    from nemf_core.adapters.generic import GenericBVHAdapter

    names = GenericBVHAdapter().profile(_Named(skeleton)).contact_joints
    if not names:
        raise ValueError(f"no foot joints (toe, foot or ankle) among {list(skeleton.names)}")
    return [skeleton.index(n) for n in names]


@dataclass(frozen=True)
class _Named:
    """The one thing the adapter's ``profile`` reads from a motion: its skeleton."""

    skeleton: object


def drawable(motion):
    """The motion in metres, without a placeholder root (a static ``joint_Root`` whose child carries
    the motion in position channels, as in the raw Bandai files), which would draw a bone from the floor."""
    from nemf_core.motion.ops import drop_root, is_static_root

    if motion.joint_translations is not None and is_static_root(motion):
        motion = drop_root(motion)
    return motion.to_units("m")


def foot_speed(motion) -> tuple[list[str], np.ndarray]:
    """(foot joint names, (T, F) horizontal speed of each foot joint in m/s): the world position's
    horizontal part (the up axis removed) differentiated by central differences (one-sided at the ends,
    ``np.gradient``), at the motion's frame rate."""
    from nemf_core.motion.kinematics import motion_global_positions

    m = drawable(motion)
    feet = foot_joints(m.skeleton)
    p = horizontal(motion_global_positions(m)[:, feet], up_vector(m.skeleton.up_axis))  # (T, F, 3)
    if m.num_frames < 2:
        return [m.skeleton.names[j] for j in feet], np.zeros((m.num_frames, len(feet)))
    v = np.gradient(p, 1.0 / m.fps, axis=0)
    return [m.skeleton.names[j] for j in feet], np.linalg.norm(v, axis=-1)


def _facing(motion, up: np.ndarray) -> np.ndarray:
    """(3,) horizontal unit vector of the root's local +Z (the Bandai skeleton's forward, and the
    generic adapter's for Y up; +Y for Z up) at frame 0."""
    import torch

    from nemf_core.rotations import quat_to_matrix

    R = quat_to_matrix(torch.from_numpy(motion.rotations[0, 0])).numpy()
    local_forward = np.array([0.0, 0.0, 1.0]) if motion.skeleton.up_axis == "y" else np.array([0.0, 1.0, 0.0])
    f = horizontal(R @ local_forward, up)
    n = np.linalg.norm(f)
    return f / n if n > 1e-6 else horizontal(np.array([1.0, 0.0, 0.0]), up)


def side_view(motion) -> SideView:
    """The side view of a motion (metres): horizontal axis along the root's travel from the first to the
    last frame, or across its facing at frame 0 (seen from the side) when it travels under
    ``MIN_TRAVEL``."""
    from nemf_core.motion.kinematics import motion_global_positions

    m = drawable(motion)
    up = up_vector(m.skeleton.up_axis)
    travel = horizontal(m.root_positions[-1] - m.root_positions[0], up)
    if np.linalg.norm(travel) >= MIN_TRAVEL:
        axis = travel / np.linalg.norm(travel)
    else:
        axis = _facing(m, up)  # the character faces along the view's horizontal: a side view
    sk = m.skeleton
    edges = [(p, j) for j, p in enumerate(sk.parents) if p >= 0]
    edges += [(p, sk.num_joints + e) for e, p in enumerate(sk.end_site_parents)]
    return SideView(motion_global_positions(m, include_end_sites=True), axis, up, edges)


def pose_frames(num_frames: int, poses: int, keys: Sequence[int] = ()) -> list[int]:
    """The frames a filmstrip shows: ``poses`` evenly spaced frames from the first to the last, each
    key replacing the nearest of them that is not a key already (so every key shows while there are no
    more keys than poses); with more keys than poses, ``poses`` of the keys, evenly chosen."""
    keys = sorted({int(k) for k in keys if 0 <= k < num_frames})
    n = max(1, min(poses, num_frames))
    if len(keys) >= n:
        return [keys[i] for i in np.linspace(0, len(keys) - 1, n).round().astype(int)]
    frames = list(np.linspace(0, num_frames - 1, n).round().astype(int))
    taken = [False] * n
    for k in keys:
        free = [i for i in range(n) if not taken[i]]
        i = min(free, key=lambda i: abs(frames[i] - k))
        frames[i], taken[i] = k, True
    return sorted({int(f) for f in frames})


def _draw_pose(ax, pts: np.ndarray, edges, colour: str, linewidth: float = 2.0) -> None:
    for a, b in edges:
        ax.plot(pts[[a, b], 0], pts[[a, b], 1], color=colour, linewidth=linewidth, solid_capstyle="round")


def draw_filmstrip(ax, view: SideView, frames: Sequence[int], keys: Sequence[int]) -> None:
    """Poses at ``frames`` side by side on ``ax``, each centred on its root, keyed ones in ``KEY_COLOUR``
    and the frame number under each."""
    pts = [view.project(f) for f in frames]
    width = max(np.ptp(p[:, 0]) for p in pts)
    spacing = max(width * 1.3, 0.6)
    floor = min(p[:, 1].min() for p in pts)
    key_set = set(keys)
    for k, (f, p) in enumerate(zip(frames, pts)):
        p = p - [p[0, 0] - k * spacing, 0.0]
        colour = KEY_COLOUR if f in key_set else POSE_COLOUR
        _draw_pose(ax, p, view.edges, colour)
        label = f"{f}" + (" (key)" if f in key_set else "")
        ax.text(k * spacing, floor - 0.08, label, ha="center", va="top", fontsize=8, color=colour)
    ax.axhline(floor, color="0.8", linewidth=1, zorder=0)
    ax.set_aspect("equal")
    ax.set_xlim(-spacing * 0.6, spacing * (len(frames) - 0.4))
    ax.set_ylim(floor - 0.3, max(p[:, 1].max() for p in pts) + 0.1)
    ax.axis("off")


def draw_foot_speed(ax, motion, keys: Sequence[int]) -> None:
    """Horizontal speed of each foot joint (m/s) over time (s), keyframes as dashed vertical lines."""
    names, speed = foot_speed(motion)
    t = np.arange(motion.num_frames) / motion.fps
    for j, name in enumerate(names):
        ax.plot(t, speed[:, j], linewidth=1.2, label=name, color=FOOT_COLOURS[j % len(FOOT_COLOURS)])
    for k, f in enumerate(keys):
        ax.axvline(
            f / motion.fps, color=KEY_COLOUR, linestyle="--", linewidth=0.8, label="key" if k == 0 else None
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("foot speed (m/s)")
    ax.set_xlim(0, max(t[-1], 1e-3))
    ax.legend(fontsize=7, ncol=min(len(names) + 1, 5), loc="upper right")
    ax.grid(alpha=0.3)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_filmstrip(
    motion, path: Path, poses: int = DEFAULT_POSES, keys: Sequence[int] = (), title: str = ""
) -> list[int]:
    """Write the filmstrip PNG (poses above, foot speed below) of ``motion``; returns the frames shown.
    ``keys``: frames of the motion to mark as keyframes."""
    plt = _pyplot()
    keys = sorted({int(k) for k in keys if 0 <= k < motion.num_frames})
    frames = pose_frames(motion.num_frames, poses, keys)
    width = max(8.0, 1.1 * len(frames))  # inches
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(width, 6.0), dpi=100)
    draw_filmstrip(top, side_view(motion), frames, keys)
    x0, x1 = top.get_xlim()
    y0, y1 = top.get_ylim()
    strip = 0.9 * width * (y1 - y0) / (x1 - x0)  # inches the poses take at equal aspect
    fig.set_size_inches(width, strip + 2.8)
    top.get_gridspec().set_height_ratios([strip, 2.4])
    if title:
        top.set_title(title, fontsize=10)
    draw_foot_speed(bottom, motion, keys)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return frames


def animation_frames(num_frames: int, fps: float, animation_fps: float = DEFAULT_ANIMATION_FPS) -> list[int]:
    """Motion frames an animation shows: every ``round(fps / animation_fps)``-th (at least every one)."""
    step = max(1, int(round(fps / animation_fps)))
    return list(range(0, num_frames, step))


def check_mp4() -> str:
    """The ffmpeg on PATH that an MP4 needs; ValueError saying so when there is none."""
    found = shutil.which("ffmpeg")
    if found is None:
        raise ValueError("--mp4 needs ffmpeg on PATH, and none was found; install ffmpeg or use --gif")
    return found


def _draw_floor(ax, centre: float, floor: float) -> None:
    """The floor line around ``centre`` (metres along the view) with a tick every 0.5 m, so that the
    root's travel shows while the camera follows it."""
    ticks = np.arange(np.floor((centre - ANIMATION_WIDTH) / 0.5), np.ceil((centre + ANIMATION_WIDTH) / 0.5))
    ticks = ticks * 0.5
    ax.plot([centre - ANIMATION_WIDTH, centre + ANIMATION_WIDTH], [floor, floor], color="0.7", linewidth=1)
    ax.plot(np.stack([ticks, ticks]), [floor, floor - 0.05], color="0.7", linewidth=1)  # (2, n): one per tick


def write_animation(
    motion, path: Path, animation_fps: float = DEFAULT_ANIMATION_FPS, keys: Sequence[int] = ()
) -> int:
    """Write an animated stick figure (side view, the camera following the root, floor ticks every
    0.5 m): a GIF (Pillow) or, for ``.mp4``, an MP4 (ffmpeg). Keyed frames are drawn in ``KEY_COLOUR``.
    Returns the number of frames written."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    plt = _pyplot()
    view = side_view(motion)
    frames = animation_frames(motion.num_frames, motion.fps, animation_fps)
    step = frames[1] - frames[0] if len(frames) > 1 else 1
    pts = [view.project(f) for f in frames]
    floor = min(p[:, 1].min() for p in pts)
    top = max(p[:, 1].max() for p in pts)
    key_set = {int(k) for k in keys}
    fig, ax = plt.subplots(figsize=(4.0, 3.6), dpi=80)

    def draw(i: int):
        ax.clear()
        p, f = pts[i], frames[i]
        centre = p[0, 0]
        _draw_floor(ax, centre, floor)
        near = any(abs(f - k) < step / 2 for k in key_set)
        _draw_pose(ax, p, view.edges, KEY_COLOUR if near else POSE_COLOUR, 2.5)
        ax.set_xlim(centre - ANIMATION_WIDTH / 2, centre + ANIMATION_WIDTH / 2)
        ax.set_ylim(floor - 0.15, top + 0.15)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title(f"frame {f}  {f / motion.fps:.2f} s" + ("  key" if near else ""), fontsize=9)
        return []

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    writer = (
        FFMpegWriter(fps=animation_fps) if path.suffix.lower() == ".mp4" else PillowWriter(fps=animation_fps)
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=writer)
    plt.close(fig)
    return len(frames)


def keyframe_frames(doc_path: Path, motion_fps: float) -> list[int]:
    """The frames of a keyframe document (``nemf_core.io.keyframes`` format) at ``motion_fps``: each
    key's ``frame`` at the document's ``fps`` taken to the nearest frame at the motion's rate. Only
    ``fps`` and the keys' ``frame`` are read (ValueError naming the field when they are not numbers)."""
    import json

    try:
        doc = json.loads(Path(doc_path).read_text(encoding="utf-8"))
        fps = float(doc["fps"])
        frames = [kf["frame"] for kf in doc["keyframes"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(
            f"{doc_path}: not a keyframe document with fps and keyframes[].frame ({exc})"
        ) from None
    if not all(isinstance(f, int) and not isinstance(f, bool) for f in frames) or not fps > 0:
        raise ValueError(f"{doc_path}: keyframes[].frame must be integers and fps positive")
    return [int(round(f * motion_fps / fps)) for f in frames]


def keyframe_motion(kf):
    """The motion a keyframe document (``nemf_core.io.keyframes.Keyframes``, T = ``kf.length``) shows
    without a model: rotations by SLERP and the root by LERP between the keys that give them (held
    before the first and after the last; joints no key gives keep the identity), in the document's
    skeleton and units."""
    import torch

    from nemf_core.motion.fill import fill_points, fill_quats
    from nemf_core.motion.motion import Motion
    from nemf_core.tasks.inbetween import keyframe_tensors

    quats, root, rot_mask, root_mask = keyframe_tensors(kf)
    if not root_mask.any():  # pose-only keys: the root stands at its rest offset
        root[:] = torch.from_numpy(kf.skeleton.offsets[0])
        root_mask[:] = True
    q, p = fill_quats(quats, rot_mask), fill_points(root, root_mask)
    return Motion(kf.skeleton, q[0].numpy(), p[0].numpy(), kf.fps)


def parse_keys(value: str | None, motion_fps: float) -> list[int]:
    """What ``--keys`` names: a keyframe document (a path ending in ``.json``) or frames ``"0,30,60"``
    (at the motion's rate); None gives no keys. ValueError naming the option on anything else."""
    if value is None:
        return []
    if value.lower().endswith(".json"):
        return keyframe_frames(Path(value), motion_fps)
    try:
        frames = [int(v) for v in value.replace(" ", "").split(",") if v]
    except ValueError:
        raise ValueError(f"--keys: expected frames like 0,30,60 or a keyframe .json, got {value!r}") from None
    if any(f < 0 for f in frames):
        raise ValueError(f"--keys: frames must be >= 0, got {value!r}")
    return frames


__all__ = [
    "DEFAULT_POSES",
    "animation_frames",
    "check_mp4",
    "foot_joints",
    "foot_speed",
    "keyframe_frames",
    "keyframe_motion",
    "parse_keys",
    "pose_frames",
    "side_view",
    "write_animation",
    "write_filmstrip",
]
