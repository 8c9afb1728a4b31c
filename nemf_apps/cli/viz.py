"""Pictures: ``nemf latent-map`` (sliding windows of motions encoded and projected to 3D with UMAP, as an
interactive HTML plot and a PNG) and ``nemf plot`` (a filmstrip of poses with foot speed below, and an
animated GIF or MP4). Drawing lives in ``nemf_apps.viz``; the core is imported inside each command, so
``nemf --help`` stays free of torch."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors
from nemf_apps.cli.rig_options import RigOpt, parse_rig
from nemf_apps.cli.tasks import DEFAULT_THREADS, CheckpointOpt, ThreadsOpt, use_threads

UnitsOpt = Annotated[str, typer.Option(help="length unit of a BVH input")]


def _load(path: Path, units: str):
    """A BVH (in ``units``) or JSON motion (on its own skeleton block)."""
    from nemf_core.io import load_motion

    return load_motion(path, **({"units": units} if path.suffix.lower() == ".bvh" else {"skeleton": None}))


def _check_suffix(path: Path | None, suffixes: tuple[str, ...], option: str) -> None:
    if path is not None and path.suffix.lower() not in suffixes:
        raise ValueError(f"{option}: {path} must end in {' or '.join(suffixes)}")


def latent_map(
    motions: Annotated[
        list[Path], typer.Argument(help="motions (.bvh or .json)", exists=True, dir_okay=False)
    ],
    out: Annotated[Path, typer.Option("--out", help="the interactive map (.html, plotly.js inline)")],
    png: Annotated[
        Path | None, typer.Option(help="the picture (.png; default: beside --out, same name)")
    ] = None,
    hop: Annotated[int, typer.Option(min=1, help="frames between window starts (the model's rate)")] = 10,
    code: Annotated[
        str, typer.Option(help="which code to map: local (z_l), global (z_g) or both (concatenated)")
    ] = "local",
    neighbors: Annotated[
        int, typer.Option(min=2, help="UMAP n_neighbors (cut to the windows less one)")
    ] = 15,
    min_dist: Annotated[float, typer.Option(min=0.0, max=1.0, help="UMAP min_dist")] = 0.8,
    seed: Annotated[int, typer.Option(help="UMAP random state")] = 0,
    units: UnitsOpt = "cm",
    rig: RigOpt = "auto",
    checkpoint: CheckpointOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """Map motions in the model's latent space, as the NeMF supplement's figure 6: windows of the
    model's clip length every --hop frames, encoded, projected to 3D with UMAP, one colour per motion,
    the windows joined in time order. A motion shorter than a clip gives one window, padded."""
    from nemf_apps.viz import latent_map as lm

    with user_errors():
        _check_suffix(out, (".html", ".htm"), "--out")
        _check_suffix(png, (".png",), "--png")
        lm.check_code(code)
        rig_map = parse_rig(rig)
        use_threads(threads)
        from nemf_core.model.checkpoint import load_checkpoint

        model = load_checkpoint(checkpoint, parts=("prior",))
        items = [
            lm.encode_windows(model, _load(path, units), name, hop, code, rig_map)
            for path, name in zip(motions, lm.unique_names(motions))
        ]
        points = lm.project_3d(
            [it.latents for it in items], seed=seed, neighbors=neighbors, min_dist=min_dist
        )
        title = f"NeMF latent map ({code} code, UMAP to 3D): windows every {hop} frames, joined in time order"
        lm.write_html(lm.latent_figure(items, points, title), out)
        png = lm.write_png(items, points, png or out.with_suffix(".png"), title)
    windows = sum(len(it.starts) for it in items)
    typer.echo(f"{len(items)} motions, {windows} windows -> {out}, {png}")


def _plotted_motion(src: Path, units: str, checkpoint: Path | None):
    """(the motion to draw, keyframes it holds): a motion file as read, or a keyframe document as its
    SLERP/LERP fill with its keys (read on its skeleton block, else on the model's skeleton)."""
    from nemf_apps.viz.filmstrip import keyframe_motion

    if src.suffix.lower() == ".json":
        try:
            doc = json.loads(src.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, ValueError):
            doc = None
        if isinstance(doc, dict) and "keyframes" in doc:
            from nemf_core.io import keyframes as kfio
            from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata
            from nemf_core.motion.skeleton import Skeleton

            skeleton = None
            if "skeleton" not in doc:
                skeleton = Skeleton.from_dict(read_metadata(checkpoint or DEFAULT_CHECKPOINT)["skeleton"])
            kf = kfio.from_dict(doc, skeleton)
            return keyframe_motion(kf), [int(f) for f in kf.frames]
    return _load(src, units), []


def plot(
    src: Annotated[
        Path,
        typer.Argument(
            help="a motion (.bvh or .json) or a keyframe document (.json)", exists=True, dir_okay=False
        ),
    ],
    out: Annotated[Path | None, typer.Option("--out", help="the filmstrip (.png)")] = None,
    poses: Annotated[int, typer.Option(min=1, max=64, help="how many poses the filmstrip shows")] = 8,
    keys: Annotated[
        str | None,
        typer.Option(help="keyframes to mark: frames of the motion (0,30,60) or a keyframe document (.json)"),
    ] = None,
    gif: Annotated[Path | None, typer.Option(help="also write an animated stick figure (.gif)")] = None,
    mp4: Annotated[
        Path | None, typer.Option(help="also write an animated stick figure (.mp4; needs ffmpeg)")
    ] = None,
    anim_fps: Annotated[float, typer.Option(min=1, max=60, help="frame rate of the animation")] = 15.0,
    units: UnitsOpt = "cm",
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="whose skeleton a keyframe document without one is on (default: bundled)"),
    ] = None,
) -> None:
    """Quick looks at a motion: a filmstrip of evenly spaced poses (side view; keyframes in red, frame
    numbers under each pose) above the horizontal speed of each foot joint in m/s, and an animated stick
    figure (--gif, --mp4). A keyframe document is drawn as the SLERP/LERP fill of its keys, keys marked."""
    from nemf_apps.viz import filmstrip as fs

    with user_errors():
        if out is None and gif is None and mp4 is None:
            raise ValueError("nothing to write: give --out FILM.png, --gif CLIP.gif or --mp4 CLIP.mp4")
        _check_suffix(out, (".png",), "--out")
        _check_suffix(gif, (".gif",), "--gif")
        _check_suffix(mp4, (".mp4",), "--mp4")
        if mp4 is not None:
            fs.check_mp4()
        motion, doc_keys = _plotted_motion(src, units, checkpoint)
        marked = sorted(set(doc_keys) | set(fs.parse_keys(keys, motion.fps)))
        written = []
        if out is not None:
            shown = fs.write_filmstrip(motion, out, poses, marked, title=src.name)
            written.append(f"{out} ({len(shown)} poses)")
        for path in (gif, mp4):
            if path is not None:
                n = fs.write_animation(motion, path, anim_fps, marked)
                written.append(f"{path} ({n} frames)")
    typer.echo(f"{src}: {motion.num_frames} frames, {len(marked)} keys -> {', '.join(written)}")
