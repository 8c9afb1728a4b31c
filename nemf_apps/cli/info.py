"""``nemf info``: a checkpoint's metadata as JSON. ``nemf rigs``: the rig presets, and the map of a motion's
skeleton onto the model's."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors
from nemf_apps.cli.rig_options import RigOpt, parse_rig


def info(
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint file (default: the bundled model)")
    ] = None,
    stats: Annotated[
        bool, typer.Option("--stats/--no-stats", help="include the normalization statistics")
    ] = False,
) -> None:
    """Print a checkpoint's metadata (config, skeleton, data provenance and license, metrics) and this
    machine's CPU kind (``cpu``: model, isa, bfloat16 hardware) as JSON."""
    from nemf_core.cpu import cpu_features
    from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata

    with user_errors():
        meta = read_metadata(checkpoint or DEFAULT_CHECKPOINT)
    if not stats:
        meta = {k: v for k, v in meta.items() if k != "stats"}
    out = {"path": str(checkpoint or DEFAULT_CHECKPOINT), **meta, "cpu": cpu_features().as_dict()}
    typer.echo(json.dumps(out, indent=2))


def rigs(
    motion: Annotated[
        Path | None,
        typer.Argument(
            help="a .bvh or .json motion: say which preset its skeleton resolves to",
            exists=True,
            dir_okay=False,
        ),
    ] = None,
    rig: RigOpt = "auto",
    units: Annotated[str, typer.Option(help="length unit of a BVH motion")] = "cm",
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint whose skeleton to map onto (default: the bundled model)")
    ] = None,
) -> None:
    """List the rig presets; with MOTION, print the preset its skeleton resolves to and the map (model
    joint -> the motion's joint) as JSON below it, a --rig map file once saved (exit status 1 when no map is found)."""
    with user_errors():
        from nemf_core.rig import PRESETS

        if motion is None:
            width = max(map(len, PRESETS))
            for name, preset in PRESETS.items():
                typer.echo(f"{name:<{width}}  {preset.description}")
            return
        rig_map = parse_rig(rig)
        from nemf_core.errors import RigMapError
        from nemf_core.io import load_motion
        from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata
        from nemf_core.motion.skeleton import Skeleton
        from nemf_core.rig import resolve_rig

        options = {"units": units} if motion.suffix.lower() == ".bvh" else {"skeleton": None}
        skeleton = load_motion(motion, **options).skeleton
        model = Skeleton.from_dict(read_metadata(checkpoint or DEFAULT_CHECKPOINT)["skeleton"])
        try:
            found = resolve_rig(skeleton, model, rig_map)
        except RigMapError as exc:
            typer.echo(f"error: {motion}: {exc}", err=True)
            raise typer.Exit(1) from None
    typer.echo(f"{motion}: {found.preset} ({len(found.joints)} of {skeleton.num_joints} joints mapped)")
    typer.echo(json.dumps(found.to_dict(), indent=2))
