"""Motion task commands: ``nemf reconstruct``, ``inbetween``, ``sample``, ``interpolate``, ``compose``, ``fit``.

Each command refuses what it can before any model loads (an output path no writer takes, iterations
over ``MAX_ITERATIONS``, an unknown ``--rig``, ``--out-units``, ``--out-up-axis`` or ``--rotation-format``),
imports the core inside the command (``nemf --help`` stays free of torch), and writes every result through
:func:`save_result`: on the input's rig, in ``--out-units`` else the input's (a BVH in centimetres, a
glTF ``.glb`` in metres), turned to ``--out-up-axis`` else the input's (a ``.glb`` is always Y up).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors
from nemf_apps.cli.rig_options import (
    OutputOptions,
    OutUnitsOpt,
    OutUpAxisOpt,
    RigOpt,
    RotationFormatOpt,
    parse_rig,
)
from nemf_core.io.formats import check_output_path
from nemf_core.optimization.iterations import DEFAULT_ITERATIONS, MAX_ITERATIONS, check_iterations

CheckpointOpt = Annotated[Path | None, typer.Option(help="checkpoint (default: the bundled model)")]
DEFAULT_THREADS = (
    1  # one optimization at batch 1 gains nothing from a second thread, and loses 2x beside a busy core
)
ThreadsOpt = Annotated[
    int,
    typer.Option(
        min=1, help="torch CPU threads (1 by default: see docs/guide/service.md#threads-and-workers)"
    ),
]


def use_threads(threads: int) -> None:
    """Run torch's CPU kernels on ``threads`` threads."""
    import torch

    torch.set_num_threads(threads)


def check_request(dst: Path | None, iterations: int | None, limit: int = MAX_ITERATIONS) -> None:
    """Refuse, before a model loads, an output path that no writer takes and ``iterations`` over
    ``limit`` (ValueError, which ``user_errors`` turns into one ``error:`` line and exit status 2)."""
    if dst is not None:
        check_output_path(dst)
    if iterations is not None:
        check_iterations(iterations, limit)


def save_result(motion, dst: Path, out: OutputOptions | None = None) -> None:
    """Write a result by ``dst``'s extension in ``out``'s conventions (:meth:`OutputOptions.save`; none
    given: BVH in centimetres, ``rig_options.BVH_UNITS``, JSON in the motion's own units, those of the input, glTF
    ``.glb`` in metres, Y up), units first, then the up axis."""
    (out or OutputOptions()).save(motion, dst)


def output_options(units: str | None, up_axis: str | None, rotation_format: str | None) -> OutputOptions:
    """The checked ``--out-units``, ``--out-up-axis`` and ``--rotation-format`` (ValueError naming the
    option, before any model loads)."""
    return OutputOptions(units, up_axis, rotation_format).check()


def keyframe_skeleton(path: Path, model_skeleton):
    """The skeleton to read a keyframe document on: None (its own rig) when it has a ``skeleton`` block,
    else the model's. A file that is not a JSON object is left to the keyframe reader to report."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError):
        return model_skeleton
    return None if isinstance(doc, dict) and "skeleton" in doc else model_skeleton


@contextmanager
def progress_bar(total: int, desc: str = "optimizing") -> Iterator[Callable[[int, int, float], None]]:
    """A tqdm bar over optimization iterations; yields the ``callback(iteration, total, loss)`` to pass on."""
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=" it", mininterval=1.0, disable=total == 0) as bar:

        def update(i: int, n: int, loss: float) -> None:
            bar.update()
            bar.set_postfix(loss=f"{loss:.4f}", refresh=False)

        yield update


def reconstruct(
    src: Annotated[Path, typer.Argument(help="input motion (.bvh or .json)", exists=True, dir_okay=False)],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh, .json or .glb)", dir_okay=False)],
    iterations: Annotated[
        int,
        typer.Option(
            min=0, help=f"test-time optimization steps, at most {MAX_ITERATIONS} (0: the encoder alone)"
        ),
    ] = DEFAULT_ITERATIONS,
    fps: Annotated[
        float | None, typer.Option(help="output frame rate (the field renders any: 60, 120, 240)")
    ] = None,
    units: Annotated[str, typer.Option(help="length unit of a BVH input")] = "cm",
    rig: RigOpt = "auto",
    out_units: OutUnitsOpt = None,
    out_up_axis: OutUpAxisOpt = None,
    rotation_format: RotationFormatOpt = None,
    checkpoint: CheckpointOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """Re-express a motion through the NeMF prior: encode, refine by test-time optimization, decode. The
    motion may be on any humanoid rig (--rig); the result comes back on it."""
    with user_errors():
        check_request(dst, iterations)
        out_opts = output_options(out_units, out_up_axis, rotation_format)
        rig_map = parse_rig(rig)
        use_threads(threads)
        from nemf_core.io import load_motion
        from nemf_core.model.checkpoint import load_checkpoint
        from nemf_core.tasks.reconstruct import reconstruct as run

        model = load_checkpoint(checkpoint)
        motion = load_motion(
            src, **({"units": units} if src.suffix.lower() == ".bvh" else {"skeleton": None})
        )
        with progress_bar(iterations) as progress:
            out = run(model, motion, iterations=iterations, fps=fps, callback=progress, rig=rig_map)
        save_result(out, dst, out_opts)
    typer.echo(f"{src} -> {dst}: {out.num_frames} frames at {out.fps:g} fps, {iterations} iterations")


def inbetween(
    keyframes: Annotated[
        Path,
        typer.Argument(
            help="keyframe JSON (see docs/guide/formats.md#keyframe-json)", exists=True, dir_okay=False
        ),
    ],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh, .json or .glb)", dir_okay=False)],
    iterations: Annotated[
        int | None,
        typer.Option(
            min=0,
            help=f"test-time optimization steps, at most {MAX_ITERATIONS} (default: the model's; "
            f"{DEFAULT_ITERATIONS} for a model without a keyframe encoder)",
        ),
    ] = None,
    start: Annotated[
        str,
        typer.Option(
            help="where the optimization starts: auto (the keyframe encoder where the model has one), "
            "encoder, or slerp (the prior's encoding of the SLERP fill)"
        ),
    ] = "auto",
    method: Annotated[
        str,
        typer.Option(
            help="auto (the checkpoint's chosen method where it can run, else nemf), nemf (the NeMF "
            "optimization), transition (the checkpoint's transition model alone) or transition+nemf (its "
            "result refined by the optimization)"
        ),
    ] = "auto",
    foot_lock: Annotated[
        bool, typer.Option("--foot-lock/--no-foot-lock", help="pin planted feet afterwards (two-bone IK)")
    ] = False,
    contact_weight: Annotated[
        float | None,
        typer.Option(min=0, help="weight of the foot-contact term in the energy (default: the model's)"),
    ] = None,
    rig: RigOpt = "auto",
    out_units: OutUnitsOpt = None,
    out_up_axis: OutUpAxisOpt = None,
    rotation_format: RotationFormatOpt = None,
    checkpoint: CheckpointOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """Fill the frames between keyframes with motion from the prior; the keyframes come back exactly.
    Keyframes longer than the model's clip run in overlapping windows. A document with a skeleton block
    is read on its own rig (mapped by --rig) and the result comes back on it; the result is at the
    keyframes' frame rate."""
    with user_errors():
        check_request(dst, iterations)
        out_opts = output_options(out_units, out_up_axis, rotation_format)
        rig_map = parse_rig(rig)
        use_threads(threads)
        from nemf_core.io import keyframes as kfio
        from nemf_core.model.checkpoint import load_checkpoint
        from nemf_core.tasks.inbetween import auto_method, check_method, default_iterations, uses_encoder
        from nemf_core.tasks.inbetween import inbetween as run

        model = load_checkpoint(checkpoint)
        uses_encoder(model, start)  # an unknown start, or encoder without one, fails before any work
        check_method(model, method)  # likewise an unknown method, or a transition one without the model
        # any rate; longer than a clip: in windows; on the document's own rig when it has a skeleton
        kf = kfio.load(keyframes, keyframe_skeleton(keyframes, model.skeleton))
        if method == "auto":
            method = auto_method(model, kf.length, kf.fps)
        n = 0 if method == "transition" else default_iterations(model) if iterations is None else iterations
        with progress_bar(n) as progress:
            out = run(
                model,
                kf,
                iterations=n,
                callback=progress,
                start=start,
                foot_lock=foot_lock,
                contact_weight=contact_weight,
                rig=rig_map,
                method=method,
            )
        save_result(out, dst, out_opts)
    how = {
        "transition": " by the transition model",
        "transition+nemf": f", {n} iterations from the transition model's result",
    }.get(method)
    if how is None:
        how = f", {n} iterations" + (
            " from the keyframe encoder" if uses_encoder(model, start) else " from the SLERP fill"
        )
    typer.echo(
        f"{keyframes} -> {dst}: {out.num_frames} frames through {len(kf.frames)} keyframes"
        + how
        + (", feet locked" if foot_lock else "")
    )


def _write_all(
    motions, out_dir: Path, stem: str, as_json: bool, out: OutputOptions | None = None
) -> list[Path]:
    """One BVH (centimetres unless ``out`` says) per motion in ``out_dir``, and a JSON beside each when
    asked."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, m in enumerate(motions):
        path = out_dir / f"{stem}_{i:03d}.bvh"
        save_result(m, path, out)
        paths.append(path)
        if as_json:
            save_result(m, path.with_suffix(".json"), out)
    return paths


JsonOpt = Annotated[bool, typer.Option("--json", help="also write each motion as JSON")]


def _load_input(path: Path, units: str):
    from nemf_core.io import load_motion

    return load_motion(path, **({"units": units} if path.suffix.lower() == ".bvh" else {}))


def sample(
    out_dir: Annotated[Path, typer.Argument(help="folder for the sampled motions", file_okay=False)],
    count: Annotated[int, typer.Option(min=1, max=1000, help="how many motions")] = 4,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    fps: Annotated[float | None, typer.Option(help="output frame rate (default: the model's)")] = None,
    target_rig: Annotated[
        Path | None,
        typer.Option(
            help="a .bvh or .json motion whose skeleton the results are put on (only its skeleton is used; "
            "default: the model's)",
            exists=True,
            dir_okay=False,
        ),
    ] = None,
    units: Annotated[str, typer.Option(help="length unit of a BVH --target-rig")] = "cm",
    rig: RigOpt = "auto",
    as_json: JsonOpt = False,
    out_units: OutUnitsOpt = None,
    out_up_axis: OutUpAxisOpt = None,
    rotation_format: RotationFormatOpt = None,
    checkpoint: CheckpointOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """New motions from the prior (z ~ N(0, I)), with translation from the GMP, on the model's skeleton
    or on --target-rig's (mapped by --rig)."""
    with user_errors():
        out_opts = output_options(out_units, out_up_axis, rotation_format)
        rig_map = parse_rig(rig)
        use_threads(threads)
        from nemf_core.model.checkpoint import load_checkpoint
        from nemf_core.tasks.sample import sample_motions

        skeleton = None if target_rig is None else _load_input(target_rig, units).skeleton
        motions = sample_motions(
            load_checkpoint(checkpoint), count, seed, fps, skeleton=skeleton, rig=rig_map
        )
        paths = _write_all(motions, out_dir, "sample", as_json, out_opts)
    typer.echo(f"wrote {len(paths)} motions to {out_dir}")


def interpolate(
    a: Annotated[Path, typer.Argument(help="first motion", exists=True, dir_okay=False)],
    b: Annotated[Path, typer.Argument(help="second motion", exists=True, dir_okay=False)],
    out_dir: Annotated[Path, typer.Argument(help="folder for the blended motions", file_okay=False)],
    steps: Annotated[int, typer.Option(min=2, max=100, help="motions from A (first) to B (last)")] = 5,
    iterations: Annotated[
        int, typer.Option(min=0, help=f"TTO steps to refine each motion's latents, at most {MAX_ITERATIONS}")
    ] = 0,
    units: Annotated[str, typer.Option(help="length unit of BVH inputs")] = "cm",
    rig: RigOpt = "auto",
    as_json: JsonOpt = False,
    out_units: OutUnitsOpt = None,
    out_up_axis: OutUpAxisOpt = None,
    rotation_format: RotationFormatOpt = None,
    checkpoint: CheckpointOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """Decode the latent line between two motions (on any rigs, mapped by --rig), on the first one's rig."""
    with user_errors():
        check_request(None, iterations)
        out_opts = output_options(out_units, out_up_axis, rotation_format)
        rig_map = parse_rig(rig)
        use_threads(threads)
        from nemf_core.model.checkpoint import load_checkpoint
        from nemf_core.tasks.blend import interpolate as run

        motions = run(
            load_checkpoint(checkpoint),
            _load_input(a, units),
            _load_input(b, units),
            steps,
            iterations,
            rig=rig_map,
        )
        paths = _write_all(motions, out_dir, "interp", as_json, out_opts)
    typer.echo(f"wrote {len(paths)} motions to {out_dir}")


def compose(
    local: Annotated[
        Path, typer.Argument(help="motion whose local (body) motion to keep", exists=True, dir_okay=False)
    ],
    global_: Annotated[
        Path,
        typer.Argument(
            metavar="GLOBAL", help="motion whose root orientation to use", exists=True, dir_okay=False
        ),
    ],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh, .json or .glb)", dir_okay=False)],
    iterations: Annotated[
        int, typer.Option(min=0, help=f"TTO steps to refine each motion's latents, at most {MAX_ITERATIONS}")
    ] = 0,
    units: Annotated[str, typer.Option(help="length unit of BVH inputs")] = "cm",
    rig: RigOpt = "auto",
    out_units: OutUnitsOpt = None,
    out_up_axis: OutUpAxisOpt = None,
    rotation_format: RotationFormatOpt = None,
    checkpoint: CheckpointOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """Swap z_g: the body motion of LOCAL with the root orientation of GLOBAL, translation from the GMP;
    on LOCAL's rig (either may be on any rig, mapped by --rig)."""
    with user_errors():
        check_request(dst, iterations)
        out_opts = output_options(out_units, out_up_axis, rotation_format)
        rig_map = parse_rig(rig)
        use_threads(threads)
        from nemf_core.model.checkpoint import load_checkpoint
        from nemf_core.tasks.blend import compose as run

        out = run(
            load_checkpoint(checkpoint),
            _load_input(local, units),
            _load_input(global_, units),
            iterations,
            rig=rig_map,
        )
        save_result(out, dst, out_opts)
    typer.echo(f"wrote {dst}")


def fit(
    src: Annotated[
        Path, typer.Argument(help="input motion (.bvh or .json), any skeleton", exists=True, dir_okay=False)
    ],
    dst: Annotated[Path, typer.Argument(help="output motion (.bvh, .json or .glb)", dir_okay=False)],
    fps: Annotated[float | None, typer.Option(help="output frame rate (default: the input's)")] = None,
    iterations: Annotated[int | None, typer.Option(min=1, help="default: 500 per 32 frames")] = None,
    units: Annotated[str, typer.Option(help="length unit of a BVH input")] = "cm",
    out_units: OutUnitsOpt = None,
    out_up_axis: OutUpAxisOpt = None,
    rotation_format: RotationFormatOpt = None,
    threads: ThreadsOpt = DEFAULT_THREADS,
) -> None:
    """Fit a single-motion NeMF (no trained prior: any skeleton, any length) and render it at any fps."""
    with user_errors():
        from nemf_core.tasks.fit import FitConfig, fit_motion

        check_request(dst, iterations, FitConfig().max_iterations)
        out_opts = output_options(out_units, out_up_axis, rotation_format)

        use_threads(threads)
        motion = _load_input(src, units)
        total = iterations or FitConfig().iterations_for(motion.num_frames)
        with progress_bar(total, "fitting") as progress:
            out = fit_motion(motion, fps=fps, iterations=total, callback=progress)
        save_result(out, dst, out_opts)
    typer.echo(
        f"{src} -> {dst}: {out.num_frames} frames at {out.fps:g} fps, {out.skeleton.num_joints} joints"
    )
