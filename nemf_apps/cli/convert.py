"""``nemf convert IN OUT``: BVH and JSON motions to BVH, JSON or binary glTF (``.glb``), by file extension,
on any skeleton."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors
from nemf_core.io.formats import ROTATION_FORMATS, check_output_path


def convert(
    src: Annotated[Path, typer.Argument(help="input motion (.bvh or .json)", exists=True, dir_okay=False)],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh, .json or .glb)", dir_okay=False)],
    units: Annotated[str, typer.Option(help="length unit of a BVH input (BVH files do not say)")] = "cm",
    up_axis: Annotated[str, typer.Option(help="up axis of a BVH input: y or z")] = "y",
    out_units: Annotated[str | None, typer.Option(help="convert lengths to this unit (m, cm, ...)")] = None,
    out_up_axis: Annotated[
        str | None, typer.Option(help="turn the motion to this up axis: y or z (a .glb is always y up)")
    ] = None,
    rotation_format: Annotated[
        str, typer.Option(help=f"rotations in a JSON output: {', '.join(ROTATION_FORMATS)}")
    ] = "quat_wxyz",
) -> None:
    """Convert a motion from BVH or JSON to BVH, JSON or glTF (the format is chosen by each file's
    extension; a .glb is written in metres, Y up, whatever the motion's units and up axis)."""
    options = {"units": units, "up_axis": up_axis} if src.suffix.lower() == ".bvh" else {}
    with user_errors():
        check_output_path(dst)
        from nemf_core.io import load_motion, save_motion
        from nemf_core.motion.axes import to_up_axis

        motion = load_motion(src, **options)
        if out_units:
            motion = motion.to_units(out_units)
        if out_up_axis:
            motion = to_up_axis(motion, out_up_axis.lower())
        save_motion(
            motion, dst, **({"rotation_format": rotation_format} if dst.suffix.lower() == ".json" else {})
        )
    typer.echo(
        f"{src} -> {dst}: {motion.num_frames} frames, {motion.skeleton.num_joints} joints, {motion.fps:g} fps"
    )
