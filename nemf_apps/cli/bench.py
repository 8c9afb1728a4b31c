"""``nemf bench ...``: benchmarks that print the figures quoted in docs/results/ and issue notes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.bench_exact import exact
from nemf_apps.cli.bench_sample import sample
from nemf_apps.cli.bench_service import service
from nemf_core.optimization.iterations import DEFAULT_ITERATIONS

app = typer.Typer(help="Measure quality and speed (protocols: docs/benchmarks.md).", no_args_is_help=True)


@app.callback()
def bench_options(
    busy: Annotated[
        int,
        typer.Option(
            min=0,
            help="keep this many cores busy with spinning processes while the benchmark runs (a loaded machine)",
        ),
    ] = 0,
) -> None:
    """Options for every benchmark."""
    from nemf_apps.bench.busy import keep_busy

    keep_busy(busy)


DataOpt = Annotated[
    Path, typer.Option(help="dataset folder from `nemf data build`", exists=True, file_okay=False)
]


def cpu_header(err: bool = False) -> None:
    """The line every ``nemf bench`` command prints first: this CPU (``nemf_core.cpu``: its model, its
    matrix-product kind and whether it has bfloat16 hardware). ``err``: on stderr (under ``--json``, so
    that stdout stays JSON)."""
    from nemf_core import cpu

    typer.echo(f"cpu: {cpu.cpu_features().describe()}", err=err)


PRECISIONS_HELP = (
    "comma-separated fp32 and/or bf16; default: this CPU's, fp32 and, only where it has bfloat16 hardware "
    "(AMX or AVX-512 BF16), bf16 (elsewhere bf16 is emulated or converted, slower than fp32: it runs when "
    "named, with a warning)"
)


def _precisions(text: str | None) -> tuple[str, ...]:
    """``--precisions`` (``nemf_core.cpu.parse_precisions``: None, the CPU's); typer.BadParameter for a
    bad one. bf16 named on a CPU without bfloat16 hardware warns (``EmulatedBf16Warning``)."""
    from nemf_core import cpu

    try:
        return cpu.parse_precisions(text)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--precisions") from None


@app.command("train-speed")
def train_speed(
    data: DataOpt = Path("cache/bandai"),
    configs: Annotated[str, typer.Option(help="comma-separated model configs")] = "default,paper",
    steps: Annotated[int, typer.Option(help="timed steps per case (after one warm-up)")] = 5,
    threads: Annotated[int | None, typer.Option(help="torch CPU threads")] = None,
    precisions: Annotated[
        str | None,
        typer.Option(help="training precisions (bf16: bfloat16 autocast), rows for each: " + PRECISIONS_HELP),
    ] = None,
) -> None:
    """Clips per second of a full training step (batch 16), in each of --precisions (float32; bf16:
    bfloat16 autocast), prior and GMP; the bf16 speed-up where both are measured."""
    import torch

    from nemf_apps.bench.train_speed import measure_training_speed
    from nemf_core.data.dataset import DatasetFolder

    precision_list = _precisions(precisions)
    cpu_header()
    if threads:
        torch.set_num_threads(threads)
    ds = DatasetFolder(data)
    typer.echo(f"{'config':8} {'network':7} {'precision':9} {'params (M)':>10} {'s/step':>8} {'clips/s':>8}")
    for config in configs.split(","):
        for kind in ("prior", "gmp"):
            rows = {p: measure_training_speed(ds, config, kind, p == "bf16", steps) for p in precision_list}
            for r in rows.values():
                typer.echo(
                    f"{r['config']:8} {r['network']:7} {r['precision']:9} {r['params_M']:10.2f} {r['s_per_step']:8.3f} {r['clips_per_s']:8.1f}"
                )
            if {"fp32", "bf16"} <= set(rows):
                speed_up = rows["fp32"]["s_per_step"] / rows["bf16"]["s_per_step"]
                typer.echo(f"{'':8} {kind:7} bf16 speed-up x{speed_up:.2f}")


@app.command()
def recon(
    data: DataOpt = Path("cache/bandai"),
    checkpoint: Annotated[Path | None, typer.Option(help="checkpoint (default: the bundled model)")] = None,
    split: Annotated[str, typer.Option(help="train, val or test")] = "test",
    iterations: Annotated[
        str, typer.Option(help="comma-separated TTO iteration counts, one row each (0: encoder only)")
    ] = "0",
    limit: Annotated[int | None, typer.Option(help="only the first N clips of the split")] = None,
    smoothness: Annotated[bool, typer.Option(help="also the mean joint speed at 30/60/120/240 fps")] = False,
    precisions: Annotated[
        str | None,
        typer.Option(
            help="TTO precisions (bf16: the fused paths' bfloat16 products), rows for each; both also "
            "compare the bf16 end results with the fp32 ones: " + PRECISIONS_HELP
        ),
    ] = None,
    local_weights: Annotated[
        str,
        typer.Option(
            help="comma-separated TTO weights of the local-rotation term (lambda_local), rows for each; 0: the training energy; 1: what nemf reconstruct uses"
        ),
    ] = "1",
    threads: Annotated[int | None, typer.Option(help="torch CPU threads")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
) -> None:
    """Reconstruction errors on a split's 128-frame clips (docs/benchmarks.md section 3), encoder only or with TTO."""
    import torch

    from nemf_apps.bench.recon import SUPER_SAMPLING_FPS, benchmark_reconstruction
    from nemf_core.data.dataset import DatasetFolder
    from nemf_core.model.checkpoint import load_checkpoint

    if threads:
        torch.set_num_threads(threads)
    precision_list = _precisions(precisions)
    try:
        weights = [float(w) for w in local_weights.split(",") if w.strip()]
    except ValueError:
        raise typer.BadParameter(
            f"comma-separated numbers, got {local_weights!r}", param_hint="--local-weights"
        ) from None
    if not weights or any(not w >= 0 for w in weights):
        raise typer.BadParameter(
            f"weights are numbers >= 0, got {local_weights!r}", param_hint="--local-weights"
        )
    from nemf_core.optimization import TTOConfig

    cpu_header(err=as_json)
    model = load_checkpoint(checkpoint, parts=("prior", "gmp"))
    ds = DatasetFolder(data)
    rows = []
    for k, n in enumerate(int(x) for x in iterations.split(",")):
        for p in precision_list if n > 0 else precision_list[:1]:
            for w in weights if n > 0 else weights[:1]:
                res = benchmark_reconstruction(
                    model,
                    ds,
                    split,
                    iterations=n,
                    limit=limit,
                    smoothness=smoothness and k == 0,
                    bf16=p == "bf16",
                    config=TTOConfig(lambda_local=w),
                )
                rows.append((n, p if n > 0 else "-", w if n > 0 else None, res))
    agreement = []
    if {"fp32", "bf16"} <= set(precision_list):
        from nemf_apps.bench.precision import agreement_lines, recon_agreement

        for n in (int(x) for x in iterations.split(",")):
            if n > 0:
                res = recon_agreement(model, ds, split, n, limit, TTOConfig(lambda_local=weights[0]))
                agreement.append((f"reconstruction, {n} iterations: bf16", res["bf16"]))
                agreement.append(
                    (
                        f"reconstruction, {n} iterations: fp32 from starts x(1 + 1e-6 noise)",
                        res["fp32 perturbed"],
                    )
                )
    if as_json:
        out = [{"iterations": n, "precision": p, "lambda_local": w, **r} for n, p, w, r in rows]
        out += [{"agreement": what, **r} for what, r in agreement]
        typer.echo(json.dumps(out))
        return
    typer.echo(
        f"reconstruction, {rows[0][3]['clips']} {split} clips of {model.clip_length} frames at {model.fps:g} fps, "
        f"batches of 32, {torch.get_num_threads()} threads"
    )
    typer.echo(
        "| TTO iterations | TTO precision | local-rotation weight | rotation (deg) | position (cm) | root orientation (deg) | translation (cm) | seconds |"
    )
    typer.echo("|---|---|---|---|---|---|---|---|")
    for n, p, w, res in rows:
        typer.echo(
            f"| {n} | {p} | {'-' if w is None else f'{w:g}'} | {res['rotation_deg']:.2f} | {res['position_cm']:.2f} | {res['orientation_deg']:.2f} "
            f"| {res.get('translation_cm', float('nan')):.2f} | {res['seconds']:.1f} |"
        )
    if agreement:
        typer.echo("")
        for line in agreement_lines(agreement):
            typer.echo(line)
    if smoothness:
        first = rows[0][3]
        typer.echo("| decoded at (fps) | " + " | ".join(f"{int(f)}" for f in SUPER_SAMPLING_FPS) + " |")
        typer.echo("|---" * (len(SUPER_SAMPLING_FPS) + 1) + "|")
        typer.echo(
            "| mean joint speed (cm/s) | "
            + " | ".join(f"{first[f'speed_cm_s_{int(f)}fps']:.1f}" for f in SUPER_SAMPLING_FPS)
            + " |"
        )


@app.command()
def speed(
    checkpoint: Annotated[Path | None, typer.Option(help="checkpoint (default: the bundled model)")] = None,
    configs: Annotated[
        str, typer.Option(help="comma-separated: the checkpoint's own ('default') and/or 'paper'")
    ] = "default,paper",
    iterations: Annotated[
        int, typer.Option(min=1, help="timed iterations per case (after one warm-up)")
    ] = 10,
    threads: Annotated[int | None, typer.Option(help="torch CPU threads")] = None,
    inbetween_frames: Annotated[
        int | None,
        typer.Option(
            min=2,
            help="also time whole in-betweenings (--inbetween-iterations) of a window this long (LAFAN1: 41)",
        ),
    ] = None,
    repeats: Annotated[int, typer.Option(min=1, help="in-betweening runs per precision (median)")] = 3,
    inbetween_iterations: Annotated[
        int | None,
        typer.Option(min=0, help="TTO iterations of each timed in-betweening (default: the model's)"),
    ] = None,
    inbetween_batches: Annotated[
        str, typer.Option(help="comma-separated numbers of windows optimized together, a row each")
    ] = "1",
    parts_frames: Annotated[
        int | None,
        typer.Option(
            min=2, help="also time each part of an iteration (forward and backward) at this many frames"
        ),
    ] = None,
    autograd_reference: Annotated[
        bool,
        typer.Option(
            "--autograd-reference",
            help="also time each in-betweening and part with the fused paths switched off (nemf_core.model.fused), the reference for them",
        ),
    ] = False,
    against_release: Annotated[
        Path | None,
        typer.Option(
            help="instead of the tables above, time the authors' released code's TTO step (this folder's "
            "tools/time_step.py, run as a subprocess) against this project's paper-sized step, alternating",
            exists=True,
            file_okay=False,
        ),
    ] = None,
    release_python: Annotated[
        str, typer.Option(help="the interpreter of the release's own environment (with --against-release)")
    ] = "python",
    batches: Annotated[
        str, typer.Option(help="comma-separated batch sizes (with --against-release)")
    ] = "1,16",
    rounds: Annotated[
        int, typer.Option(min=1, help="alternating rounds per case and batch (with --against-release)")
    ] = 5,
    warm: Annotated[
        int,
        typer.Option(min=0, help="untimed steps before each round's --iterations (with --against-release)"),
    ] = 3,
    flops: Annotated[
        bool,
        typer.Option(
            "--flops", help="also count the FLOPs of one step of each side (with --against-release)"
        ),
    ] = False,
    precisions: Annotated[
        str | None,
        typer.Option(
            help="TTO precisions timed (bf16: the fused paths' bfloat16 products), columns (rows with "
            "--against-release) for each; the bf16 speed-up and the bf16 vs fp32 root distance where both "
            "are: " + PRECISIONS_HELP
        ),
    ] = None,
) -> None:
    """Seconds per test-time optimization iteration at batch 1 and one clip, in each of --precisions (fp32, bf16),
    decoder only and with the GMP; with --inbetween-frames, wall seconds of a default in-betweening of that window;
    with --parts-frames, each part's share. With --against-release DIR, only the side-by-side comparison with the
    released code instead (per-round ms per step and the median ratio release / ours with its quartiles; >1: this
    project is faster)."""
    import torch

    from nemf_apps.bench.tto_speed import model_with_config, seconds_per_iteration
    from nemf_core.model.checkpoint import load_checkpoint
    from nemf_core.model.config import model_config

    precision_list = _precisions(precisions)
    if autograd_reference and "fp32" not in precision_list:
        raise typer.BadParameter(
            "--autograd-reference is compared with the fp32 run: add fp32", param_hint="--precisions"
        )
    if against_release is not None:
        from nemf_apps.bench.release_speed import ReleaseError, paper_model, run_comparison

        sizes = _batch_sizes(batches)
        cpu_header()
        try:
            run_comparison(
                against_release,
                release_python,
                sizes,
                rounds,
                warm,
                iterations,
                threads or 1,
                flops,
                model=paper_model(like=load_checkpoint(checkpoint, parts=("prior",)).skeleton),
                echo=typer.echo,
                precisions=precision_list,
            )
        except ReleaseError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from None
        return
    cpu_header()
    if threads:
        torch.set_num_threads(threads)
    base = load_checkpoint(checkpoint)
    typer.echo(
        f"TTO seconds per iteration, batch 1, {base.clip_length} frames, {torch.get_num_threads()} threads"
    )
    n = DEFAULT_ITERATIONS
    both = {"fp32", "bf16"} <= set(precision_list)
    typer.echo(
        "| config | part | "
        + "".join(f"{p} s/it | " for p in precision_list)
        + ("bf16 speed-up | " if both else "")
        + f"{n} iterations {' / '.join(precision_list)} (s) |"
    )
    typer.echo("|---|---|" + "---|" * (len(precision_list) + both + 1))
    for name in configs.split(","):
        model = base if name == "default" else model_with_config(base, model_config(name))
        for with_gmp in (False, True):
            secs = {
                p: seconds_per_iteration(model, with_gmp, p == "bf16", iterations) for p in precision_list
            }
            part = "decoder + GMP" if with_gmp else "decoder"
            typer.echo(
                f"| {name} | {part} | "
                + "".join(f"{v:.4f} | " for v in secs.values())
                + (f"x{secs['fp32'] / secs['bf16']:.2f} | " if both else "")
                + " / ".join(f"{n * v:.0f}" for v in secs.values())
                + " |"
            )
    if parts_frames:
        import statistics
        from contextlib import nullcontext

        from nemf_apps.bench.tto_speed import autograd_paths, part_seconds

        paths = ["fused paths"] + (["autograd path"] if autograd_reference else [])
        rounds: dict[str, list[dict[str, float]]] = {p: [] for p in paths}
        for _ in range(5):  # the paths alternate, so a slow spell of the machine hits both
            for path in paths:
                with autograd_paths(base) if path == "autograd path" else nullcontext():
                    rounds[path].append(part_seconds(base, parts_frames))
        rows = {p: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for p, rs in rounds.items()}
        typer.echo(
            f"\nparts of one TTO iteration (forward and backward), batch 1, {parts_frames} frames, ms, "
            "median over 5 alternating rounds of the median of 20"
        )
        typer.echo("| path | " + " | ".join(rows["fused paths"]) + " |")
        typer.echo("|---|" + "---|" * len(rows["fused paths"]))
        for path, parts in rows.items():
            typer.echo(f"| {path} | " + " | ".join(f"{v:.1f}" for v in parts.values()) + " |")
    if inbetween_frames:
        from nemf_apps.bench.tto_speed import inbetween_seconds
        from nemf_core.tasks.inbetween import default_config

        batches = [int(b) for b in inbetween_batches.split(",") if b.strip()]
        typer.echo(
            f"\nin-betweening {inbetween_frames}-frame windows (10 context frames and the last keyed), "
            f"{default_config(base).iterations if inbetween_iterations is None else inbetween_iterations} iterations, "
            f"median of {repeats}, {torch.get_num_threads()} threads"
        )
        per_window = "fp32" if "fp32" in precision_list else "bf16"
        head = (
            ["windows together"]
            + [f"{p} (s)" for p in precision_list]
            + (["bf16 speed-up"] if both else [])
            + [f"{per_window} s per window"]
            + (["bf16 vs fp32 root (cm)"] if both else [])
        )
        if autograd_reference:
            head += ["autograd path (s)", "fused-path speed-up", "autograd vs fused root, max (cm)"]
        typer.echo("| " + " | ".join(head) + " |")
        typer.echo("|---" * len(head) + "|")
        for b in batches:
            r = inbetween_seconds(
                base,
                inbetween_frames,
                iterations=inbetween_iterations,
                repeats=repeats,
                batch=b,
                autograd_reference=autograd_reference,
                precisions=precision_list,
            )
            cells = [f"{b}"] + [f"{r[f'{p}_s']:.2f}" for p in precision_list]
            cells += [f"x{r['fp32_s'] / r['bf16_s']:.2f}"] if both else []
            cells += [f"{r[f'{per_window}_s'] / b:.2f}"]
            cells += [f"{100 * r['bf16_vs_fp32_root_m']:.2f}"] if both else []
            if autograd_reference:
                cells += [
                    f"{r['autograd_s']:.2f}",
                    f"x{r['autograd_s'] / r['fp32_s']:.2f}",
                    f"{100 * r['autograd_vs_fp32_root_m']:.3f}",
                ]
            typer.echo("| " + " | ".join(cells) + " |")
        if "fp32" in precision_list:
            from nemf_apps.bench.tto_speed import iteration_anatomy

            a = iteration_anatomy(base, inbetween_frames)
            typer.echo(
                f"\none fp32 iteration of it at batch 1: {a['ms']:.1f} ms (median of 20); {a['mflop']:.0f} MFLOP of "
                f"matrix products, {a['products_ms_at_limit']:.1f} ms at this run's float32 limit of "
                f"{a['fp32_limit_gflops']:.0f} GFLOP/s; {a['operator_calls']} operator calls"
            )


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def _batch_sizes(text: str) -> tuple[int, ...]:
    """``--batches``: comma-separated positive integers; typer.BadParameter otherwise."""
    try:
        sizes = tuple(_ints(text))
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1:
        raise typer.BadParameter("batch sizes must be positive integers", param_hint="--batches")
    return sizes


def _method_specs(texts: list[str] | None) -> list:
    """The parsed ``--method`` specs (none: the default methods); typer.BadParameter for a bad one."""
    from nemf_apps.bench.inbetween import METHODS, MethodSpecError, parse_method

    try:
        return [parse_method(t) for t in texts or METHODS]
    except MethodSpecError as e:
        raise typer.BadParameter(str(e), param_hint="--method") from None


METHOD_HELP = (
    "a method, repeatable (default: Zero-Vel, Interp, NeMF): Interp, Zero-Vel, NeMF, or a NeMF variant as "
    "comma-separated key=value pairs: start=auto|encoder|slerp, iterations=N (default: --iterations), "
    "contact=W (foot-contact weight, default 0), lock=0|1 (foot lock after the TTO), checkpoint=PATH "
    "(default: --checkpoint), label=TEXT; e.g. --method start=slerp,iterations=600 --method "
    "start=encoder,iterations=50,contact=1"
)


@app.command()
def inbetween(
    data: DataOpt = Path("cache/bandai"),
    checkpoint: Annotated[Path | None, typer.Option(help="checkpoint (default: the bundled model)")] = None,
    split: Annotated[
        str, typer.Option(help="the split scored (train windows give the L2P normalization)")
    ] = "test",
    protocols: Annotated[str, typer.Option(help="comma-separated: lafan1, nemf")] = "lafan1,nemf",
    transitions: Annotated[str, typer.Option(help="LAFAN1 transition lengths (frames)")] = "5,15,30,45",
    gaps: Annotated[str, typer.Option(help="NeMF protocol: centred gap lengths (frames)")] = "10,20,30",
    keyframe_steps: Annotated[
        str, typer.Option(help="NeMF protocol: keyframe spacings (frames)")
    ] = "5,10,15,20",
    limit: Annotated[
        int | None, typer.Option(min=1, help="at most N windows (and N clips), evenly spaced over the split")
    ] = None,
    method: Annotated[list[str] | None, typer.Option("--method", metavar="SPEC", help=METHOD_HELP)] = None,
    iterations: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="TTO iterations of the NeMF variants that give none (default: each model's own in-betweening count)",
        ),
    ] = None,
    batch_size: Annotated[int, typer.Option(min=1, help="windows optimized together")] = 64,
    bf16: Annotated[
        bool, typer.Option(help="the TTO in bfloat16 (the fused paths' bfloat16 products)")
    ] = False,
    precision_check: Annotated[
        bool,
        typer.Option(
            "--precision-check",
            help="also run the default NeMF in-betweening of the LAFAN1 windows in fp32 and in bf16 and "
            "compare their end results (root orientation and position over the transition), where "
            "--precisions has both",
        ),
    ] = False,
    precisions: Annotated[
        str | None,
        typer.Option(
            help="the precisions --precision-check may run; it runs where both are: " + PRECISIONS_HELP
        ),
    ] = None,
    threads: Annotated[
        int | None, typer.Option(min=1, help="torch CPU threads (1 is fastest on a busy machine)")
    ] = None,
    rig: Annotated[
        str | None,
        typer.Option(
            help="score the LAFAN1 protocol on this stock rig instead of the model's skeleton: cmu (the "
            "31-joint CMU-style rig, cm, Y up) or another of nemf_core.rig.stock; the windows are resampled "
            "to --rig-fps and retargeted to it, NeMF in-betweens the keys on the rig (the NeMF protocol "
            "stays on the model's skeleton)",
        ),
    ] = None,
    rig_fps: Annotated[
        float | None,
        typer.Option(
            min=1.0,
            help="with --rig: its frame rate (default 120); context and transitions last as many seconds as at the model's rate",
        ),
    ] = None,
    csv: Annotated[Path | None, typer.Option(help="also write every row to this CSV file")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON rows instead of tables")] = False,
) -> None:
    """In-betweening: LAFAN1 protocol (L2Q, L2P, NPSS, foot skating, seconds) and NeMF protocol (errors on
    missing frames) for NeMF variants, Interp and Zero-Vel on the same windows (docs/benchmarks.md
    sections 1 and 2). The NeMF protocol leaves Zero-Vel out unless --method names it. With --rig, the
    LAFAN1 protocol runs on that rig at --rig-fps (its rows and tables say so)."""
    import sys
    import time

    import torch

    from nemf_apps.bench import inbetween as bench
    from nemf_core import cpu
    from nemf_core.data.dataset import DatasetFolder
    from nemf_core.model.checkpoint import load_checkpoint

    specs = _method_specs(method)
    precision_list = _precisions(precisions)
    checked = precision_check and {"fp32", "bf16"} <= set(precision_list)
    wanted = {p.strip() for p in protocols.split(",")}
    if unknown := wanted - {"lafan1", "nemf"}:
        raise typer.BadParameter(f"unknown protocol(s) {sorted(unknown)}", param_hint="--protocols")
    if rig_fps is not None and rig is None:
        raise typer.BadParameter("--rig-fps needs --rig", param_hint="--rig-fps")
    if rig is not None and "lafan1" not in wanted:
        raise typer.BadParameter("--rig scores the LAFAN1 protocol: add lafan1", param_hint="--protocols")
    if precision_check and ("lafan1" not in wanted or rig is not None):
        raise typer.BadParameter("--precision-check runs on the LAFAN1 windows of the model's skeleton")
    cpu_header(err=as_json)
    if bf16:
        cpu.use_bf16(True, "--bf16")  # warns where the CPU has no bfloat16 hardware
    if precision_check and not checked:
        typer.echo(
            f"--precision-check left out: it compares fp32 with bf16, and --precisions is "
            f"{','.join(precision_list)} (bf16 only where the CPU has bfloat16 hardware; "
            "--precisions fp32,bf16 runs it anyway)",
            err=True,
        )
    if threads:
        torch.set_num_threads(threads)
    ds = DatasetFolder(data)

    def load(path: Path | None, hint: str = "--method"):
        if path is not None and not path.is_file():
            raise typer.BadParameter(f"no checkpoint file {str(path)!r}", param_hint=hint)
        m = load_checkpoint(path)
        m.check_skeleton(ds.skeleton)
        return m

    model = load(checkpoint, "--checkpoint")
    default = bench.checkpoint_key(checkpoint)
    try:  # each checkpoint loaded once (resolve_methods caches by file)
        variants = bench.resolve_methods(
            specs,
            lambda path: model if bench.checkpoint_key(path) == default else load(path),
            checkpoint,
            iterations,
            bf16,
        )
    except bench.MethodSpecError as e:
        raise typer.BadParameter(str(e), param_hint="--method") from None
    started = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {msg}", file=sys.stderr, flush=True)

    scoring = None
    if rig is not None:
        from nemf_apps.bench.rig_inbetween import RIG_FPS, rig_scoring

        try:
            scoring = rig_scoring(model, rig, RIG_FPS if rig_fps is None else rig_fps)
        except ValueError as e:
            raise typer.BadParameter(str(e), param_hint="--rig") from None

    def report(label: str, k: int) -> None:
        log(f"  {label} {k} done")

    methods = bench.completions(variants, batch_size, progress=report)
    rows: list[dict] = []
    agreement: list[tuple[str, dict]] = []
    if "lafan1" in wanted:
        windows = bench.lafan_windows(model, (m for _, m in ds.motions(split)))
        total = len(windows)
        windows = windows.subset(limit)
        train = bench.lafan_windows(model, (m for _, m in ds.motions("train")))
        if scoring is not None:
            log(f"L2P normalization: {len(train)} train windows on the {rig} rig at {scoring.fps:g} fps")
        std = bench.position_std(model, train, scoring)
        where = "" if scoring is None else f" on the {rig} rig at {scoring.fps:g} fps"
        log(f"LAFAN1{where}: {len(windows)} of {total} {split} windows")
        lafan_methods = (
            methods if scoring is None else bench.completions(variants, batch_size, report, scoring)
        )
        try:
            rows += bench.benchmark_lafan(model, windows, std, lafan_methods, _ints(transitions), scoring)
        except bench.TransitionError as e:
            raise typer.BadParameter(str(e), param_hint="--transitions") from None
        if checked:
            from nemf_apps.bench.precision import inbetween_agreement

            log(
                "precision check: the default in-betweening in fp32 and in bf16, and fp32 on perturbed inputs"
            )
            for what, n, res in inbetween_agreement(
                model, windows, _ints(transitions), batch_size=batch_size
            ):
                agreement.append((f"LAFAN1 in-betweening, transition {n}, {what}", res))
    if "nemf" in wanted:
        clips = bench.split_clips(ds, split)
        total = len(clips)
        clips = clips.subset(limit)
        log(f"NeMF protocol: {len(clips)} of {total} {split} clips")
        nemf_methods = methods if method else {k: v for k, v in methods.items() if k != "Zero-Vel"}
        rows += bench.benchmark_nemf_protocol(model, clips, nemf_methods, _ints(gaps), _ints(keyframe_steps))
    log("done")
    described = {v.label: v.describe() for v in variants if v.is_nemf}
    for r in rows:
        if r["method"] in described:
            r["spec"] = described[r["method"]]
    if csv is not None:
        bench.write_csv(rows, csv)
    if as_json:
        typer.echo(json.dumps(rows))
        return
    setup = "; ".join(
        [
            f"batches of {batch_size}, {torch.get_num_threads()} threads, {'bf16' if bf16 else 'fp32'} TTO, "
            f"{'model ' + str(checkpoint) if checkpoint else 'bundled model'}",
            *(f"{label}: {d}" for label, d in described.items()),
        ]
    )
    for line in bench.format_tables(rows, split, setup):
        typer.echo(line)
    if agreement:
        from nemf_apps.bench.precision import agreement_lines

        typer.echo("")
        for line in agreement_lines(agreement):
            typer.echo(line)


LIMITS_BUDGET_S = 45.0


@app.command()
def limits(
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint whose skeleton the SMPL rig takes its bone lengths from")
    ] = None,
    batches: Annotated[str, typer.Option(help="comma-separated batch sizes")] = "1,16",
    iterations: Annotated[
        int, typer.Option(min=1, help="timed calls per part (median), at most: fewer where --budget is spent")
    ] = 5,
    threads: Annotated[int, typer.Option(min=1, help="torch CPU threads")] = 1,
    precisions: Annotated[
        str | None, typer.Option(help="the limits measured and the parts' rows: " + PRECISIONS_HELP)
    ] = None,
    budget: Annotated[
        float,
        typer.Option(
            min=0.1,
            help="seconds the measurement aims at: each precision's product limit takes a tenth (5 s at "
            "most), the parts share the rest; each part still gets its FLOP count (its first call) and one "
            "timed call, so large batches on a slow CPU take longer",
        ),
    ] = LIMITS_BUDGET_S,
) -> None:
    """FLOPs of the parts of one paper-sized TTO step (field, GMP, whole step; in each of --precisions) and the
    fraction of this CPU's matrix-product limits in those precisions, measured in the same run, that each
    reaches; within about --budget seconds."""
    import time

    import torch

    from nemf_apps.bench.limits import LIMIT_BUDGET_S, limits_table, measure_limit, measure_parts
    from nemf_apps.bench.release_speed import paper_model
    from nemf_core.model.checkpoint import load_checkpoint

    precision_list = _precisions(precisions)
    sizes = _batch_sizes(batches)
    cpu_header()
    torch.set_num_threads(threads)
    began = time.perf_counter()
    product_limits = {p: measure_limit(p, min(LIMIT_BUDGET_S, budget / 10)) for p in precision_list}
    model = paper_model(like=load_checkpoint(checkpoint, parts=("prior",)).skeleton)
    left = budget - (time.perf_counter() - began)
    rows = measure_parts(model, sizes, iterations, precision_list, budget_s=max(left, 0.0))
    typer.echo(
        f"paper-sized networks, random weights, {model.skeleton.num_joints}-joint SMPL skeleton, "
        f"{model.clip_length} frames; FLOPs of matrix products and convolutions, forward and backward; "
        f"{time.perf_counter() - began:.0f} s of measurement (budget {budget:g} s)"
    )
    for line in limits_table(rows, product_limits):
        typer.echo(line)


app.command("service")(service)
app.command("exact")(exact)
app.command("sample")(sample)
