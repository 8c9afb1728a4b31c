"""Motion task commands on a trained checkpoint: ``nemf reconstruct`` (more tasks to come)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

CheckpointOpt = Annotated[Path | None, typer.Option(help="checkpoint (default: the bundled model)")]


def reconstruct(
    src: Annotated[Path, typer.Argument(help="input motion (.bvh or .json)", exists=True, dir_okay=False)],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh or .json)", dir_okay=False)],
    iterations: Annotated[int, typer.Option(min=0, help="test-time optimization steps (0: the encoder alone)")] = 600,
    fps: Annotated[float | None, typer.Option(help="output frame rate (the field renders any: 60, 120, 240)")] = None,
    units: Annotated[str, typer.Option(help="length unit of a BVH input")] = "cm",
    checkpoint: CheckpointOpt = None,
) -> None:
    """Re-express a motion through the NeMF prior: encode, refine by test-time optimization, decode."""
    from tqdm import tqdm

    from nemf_core.checkpoint import CheckpointError, SkeletonMismatchError, load_checkpoint
    from nemf_core.errors import MotionFormatError
    from nemf_core.io import load_motion, save_motion
    from nemf_core.tasks.reconstruct import reconstruct as run

    try:
        model = load_checkpoint(checkpoint)
        motion = load_motion(src, **({"units": units} if src.suffix.lower() == ".bvh" else {"skeleton": None}))
        with tqdm(total=iterations, desc="optimizing", unit=" it", mininterval=1.0, disable=iterations == 0) as bar:
            def progress(i: int, n: int, loss: float) -> None:
                bar.update()
                bar.set_postfix(loss=f"{loss:.4f}", refresh=False)

            out = run(model, motion, iterations=iterations, fps=fps, callback=progress)
        save_motion(out, dst)
    except (MotionFormatError, CheckpointError, SkeletonMismatchError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{src} -> {dst}: {out.num_frames} frames at {out.fps:g} fps, {iterations} iterations")


def inbetween(
    keyframes: Annotated[Path, typer.Argument(help="keyframe JSON (see README)", exists=True, dir_okay=False)],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh or .json)", dir_okay=False)],
    iterations: Annotated[int, typer.Option(min=0, help="test-time optimization steps")] = 600,
    checkpoint: CheckpointOpt = None,
) -> None:
    """Fill the frames between keyframes with motion from the prior; the keyframes come back exactly."""
    from tqdm import tqdm

    from nemf_core.checkpoint import CheckpointError, load_checkpoint
    from nemf_core.errors import MotionFormatError
    from nemf_core.io import keyframes as kfio
    from nemf_core.io import save_motion
    from nemf_core.tasks.inbetween import inbetween as run

    try:
        model = load_checkpoint(checkpoint)
        kf = kfio.load(keyframes, model.skeleton, max_length=model.clip_length)
        with tqdm(total=iterations, desc="optimizing", unit=" it", mininterval=1.0, disable=iterations == 0) as bar:
            out = run(model, kf, iterations=iterations, callback=lambda i, n, loss: (bar.update(), bar.set_postfix(loss=f"{loss:.4f}", refresh=False)))
        save_motion(out.to_units("cm") if dst.suffix.lower() == ".bvh" else out, dst)
    except (MotionFormatError, CheckpointError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{keyframes} -> {dst}: {out.num_frames} frames through {len(kf.frames)} keyframes, {iterations} iterations")
