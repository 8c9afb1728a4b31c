"""The latent map of the NeMF supplement (section 3.4, "Time translation in latent space"): windows of
each motion every 10 frames (clips that overlap by all but 10 frames), encoded by the prior's encoder,
projected to 3D with UMAP and drawn one colour per motion, the windows joined in time order.

Each window is the model's clip length (128 frames at the model's 30 fps), taken after the motion is
put on the model's skeleton and resampled to the model's rate, and canonicalized on its own (facing
forward above the origin at its first frame), as reconstruction does. A motion shorter than one clip gives
one window padded with its last frame (as ``tasks.reconstruct.fit_latents`` pads it).

The map uses the local code ``z_l`` by default, the latent of the local motion (the body's movement in
the pelvis frame), which is what the supplement's "latent variables" are; ``code="global"`` uses the
root-orientation code ``z_g``, ``code="both"`` the concatenation ``[z_l, z_g]``. Codes are the encoders'
means (no sampling), so a map is deterministic.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

WINDOW_HOP = 10
"""Frames (at the model's rate) between the starts of consecutive windows, as in the supplement."""
CODES = ("local", "global", "both")
ENCODE_BATCH = 32
"""Windows whose features are computed together (the encoder still runs one clip at a time)."""
MIN_UMAP_POINTS = 4
"""Below this many windows there is nothing for UMAP to embed: the map is their PCA instead."""
DEFAULT_NEIGHBORS = 15
DEFAULT_MIN_DIST = 0.8
"""UMAP's min_dist: 0.8 spreads each motion's windows enough to see their path (UMAP's 0.1 packs each
motion into a dot beside the others' at this scale: 10-20 windows a motion)."""


@dataclass(frozen=True)
class MotionLatents:
    """The windows of one motion and their codes.

    name: the motion's label in the map. starts: (N,) first frame of each window, at the model's rate
    (``fps``). latents: (N, Z) float32 codes (Z = z_l, z_g or both, by ``code``).
    """

    name: str
    starts: np.ndarray
    latents: np.ndarray
    fps: float


def window_starts(num_frames: int, length: int, hop: int = WINDOW_HOP) -> list[int]:
    """First frames of the ``length``-frame windows every ``hop`` frames that fit in ``num_frames``:
    ``0, hop, 2 hop, ...`` up to ``num_frames - length``; frames after the last full window are left out,
    as a sliding window does. A motion shorter than ``length`` gives ``[0]`` (one padded window)."""
    if hop < 1 or length < 1 or num_frames < 1:
        raise ValueError(f"need positive frames, length and hop, got {num_frames}, {length}, {hop}")
    return list(range(0, max(num_frames - length, 0) + 1, hop))


def _select(z_local, z_global, code: str) -> np.ndarray:
    """(B, Z) the chosen code of a batch: z_l (B, Zl), z_g (B, Zg) or both concatenated."""
    import torch

    parts = {"local": [z_local], "global": [z_global], "both": [z_local, z_global]}[code]
    return torch.cat(parts, dim=1).float().numpy()


def check_code(code: str) -> str:
    """``code`` when it is one of ``CODES``, else ValueError naming the option."""
    if code not in CODES:
        raise ValueError(f"--code: unknown code {code!r}; use one of {', '.join(CODES)}")
    return code


def encode_windows(
    model,
    motion,
    name: str,
    hop: int = WINDOW_HOP,
    code: str = "local",
    rig="auto",
    batch: int = ENCODE_BATCH,
) -> MotionLatents:
    """Encode the windows of ``motion`` (any rig that ``rig`` maps onto the model's, any units and rate)
    every ``hop`` frames at the model's rate; returns their starts and codes (:class:`MotionLatents`)."""
    import torch

    from nemf_core.motion.ops import resample
    from nemf_core.tasks.common import canonicalize, encode, motion_tensors, pad_to_clip
    from nemf_core.tasks.rigs import motion_on_model

    check_code(code)
    on_model, _, _ = motion_on_model(model, motion, rig)
    m = resample(on_model, model.fps)  # metres, the model's skeleton and rate
    L = model.clip_length
    starts = window_starts(m.num_frames, L, hop)
    codes = []
    with torch.no_grad():
        for b in range(0, len(starts), batch):
            clips = [canonicalize(model, m.frames(s, s + L)).motion for s in starts[b : b + batch]]
            tensors = [motion_tensors(c) for c in clips]
            local_R = torch.cat([pad_to_clip(t[0], L) for t in tensors])  # (B, L, J, 3, 3)
            root = torch.cat([pad_to_clip(t[1], L) for t in tensors])  # (B, L, 3)
            codes.append(_select(*encode(model, local_R, root), code))
    return MotionLatents(name, np.asarray(starts), np.concatenate(codes), float(model.fps))


def _pca_3d(x: np.ndarray) -> np.ndarray:
    """(N, 3) the first three principal components of (N, Z) points, zero-padded where N or Z < 3."""
    centred = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    proj = centred @ vt[:3].T
    return np.pad(proj, ((0, 0), (0, 3 - proj.shape[1])))


def warm_up() -> None:
    """Compile UMAP's numba kernels into numba's on-disk cache with one small projection, so that the
    first real ``nemf latent-map`` (and the compiled-path test) does not wait for the compiler (about
    25 s on the AMX machine, 2.5 minutes on the AVX2 one). ``.ci/run`` calls it after installing."""
    import numpy as np

    rng = np.random.default_rng(0)
    project_3d([rng.normal(size=(8, 16)) + 5 * k for k in range(2)], seed=0)
    project_3d([rng.normal(size=(5, 16))])


def project_3d(
    latents: Sequence[np.ndarray],
    seed: int = 0,
    neighbors: int = DEFAULT_NEIGHBORS,
    min_dist: float = DEFAULT_MIN_DIST,
) -> list[np.ndarray]:
    """UMAP of all motions' codes together to 3D: one (N_i, 3) array per (N_i, Z) input, in order.

    ``seed`` fixes UMAP's random state (which also makes it single-threaded), so the same codes give the
    same map. ``neighbors`` is cut to the number of windows less one where there are fewer; under
    ``MIN_UMAP_POINTS`` windows the map is their PCA (UMAP cannot embed 1-3 points).
    """
    x = np.concatenate([np.asarray(z, dtype=np.float32) for z in latents])
    if len(x) < MIN_UMAP_POINTS:
        y = _pca_3d(x.astype(np.float64))
    else:
        import umap

        reducer = umap.UMAP(
            n_components=3,
            n_neighbors=max(2, min(neighbors, len(x) - 1)),
            min_dist=min_dist,
            random_state=seed,
            n_jobs=1,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # small-data and random_state/n_jobs notices
            y = reducer.fit_transform(x)
    return np.split(np.asarray(y, dtype=np.float64), np.cumsum([len(z) for z in latents])[:-1])


def hover_texts(item: MotionLatents) -> list[str]:
    """One label per window: the motion's name and the window's first frame (and its time in seconds)."""
    return [f"{item.name}<br>start frame {s} ({s / item.fps:.2f} s)" for s in item.starts]


def latent_figure(items: Sequence[MotionLatents], points: Sequence[np.ndarray], title: str = ""):
    """A plotly figure: one ``scatter3d`` trace per motion (lines and markers through its windows in time
    order, hover text = name and start frame). ``points``: one (N_i, 3) array per item."""
    import plotly.graph_objects as go

    fig = go.Figure()
    for item, p in zip(items, points):
        fig.add_trace(
            go.Scatter3d(
                x=p[:, 0].tolist(),
                y=p[:, 1].tolist(),
                z=p[:, 2].tolist(),
                mode="lines+markers",
                name=item.name,
                text=hover_texts(item),
                hoverinfo="text",
                marker={"size": 3},
                line={"width": 3},
            )
        )
    fig.update_layout(
        title=title or "NeMF latent map (UMAP to 3D)",
        scene={"xaxis_title": "UMAP 1", "yaxis_title": "UMAP 2", "zaxis_title": "UMAP 3"},
        legend={"itemsizing": "constant"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
    )
    return fig


def write_html(fig, path: Path) -> Path:
    """Write the figure as one HTML file with plotly.js inline (it works offline)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(str(path), include_plotlyjs=True, full_html=True)
    return path


def write_png(
    items: Sequence[MotionLatents], points: Sequence[np.ndarray], path: Path, title: str = ""
) -> Path:
    """A matplotlib 3D picture of the map: per motion a line through its windows in time order, a dot
    per window and a larger one at its first window, one colour per motion, a legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(10.0, 6.5), dpi=100)
    ax = fig.add_axes((0.0, 0.04, 0.7, 0.88), projection="3d")
    for k, (item, p) in enumerate(zip(items, points)):
        colour = f"C{k % 10}"
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, linewidth=1.2, label=item.name)
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], color=colour, s=8, depthshade=False)
        ax.scatter(*p[0], color=colour, s=40, edgecolors="black", depthshade=False)
    _fit_box(ax, np.concatenate(points))
    ax.set_xlabel("UMAP 1")
    ax.set_ylabel("UMAP 2")
    ax.set_zlabel("UMAP 3")
    fig.suptitle(title or "NeMF latent map (UMAP to 3D)", fontsize=10)
    fig.legend(loc="center left", fontsize=8, bbox_to_anchor=(0.72, 0.5), frameon=False)
    fig.text(0.73, 0.3, "large dot: each motion's first window", fontsize=8, color="0.3")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _fit_box(ax, p: np.ndarray) -> None:
    """Axis limits around the (N, 3) points with a 5% margin (each axis to its own scale: the box is a
    cube, so a map that is long along one UMAP axis still fills it)."""
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    lo, hi = lo - 0.05 * span, hi + 0.05 * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])


def unique_names(paths: Sequence[Path]) -> list[str]:
    """Labels for the motions: each file's stem, with ``#2``, ``#3`` ... where stems repeat."""
    seen: dict[str, int] = {}
    names = []
    for p in paths:
        seen[p.stem] = seen.get(p.stem, 0) + 1
        names.append(p.stem if seen[p.stem] == 1 else f"{p.stem}#{seen[p.stem]}")
    return names


__all__ = [
    "CODES",
    "WINDOW_HOP",
    "MotionLatents",
    "encode_windows",
    "hover_texts",
    "latent_figure",
    "project_3d",
    "unique_names",
    "window_starts",
    "write_html",
    "write_png",
]
