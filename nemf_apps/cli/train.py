"""``nemf train prior|gmp|bundle``: train the NeMF networks on a built dataset and bundle a checkpoint."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors

app = typer.Typer(help="Train the NeMF prior and global motion predictor.", no_args_is_help=True)

ConfigOpt = Annotated[str, typer.Option("--config", help="model config: default (CPU-sized) or paper")]
DataOpt = Annotated[
    Path, typer.Option(help="dataset folder from `nemf data build`", exists=True, file_okay=False)
]
OutOpt = Annotated[Path, typer.Option(help="run folder (re-running resumes from its state.pt)")]
EpochsOpt = Annotated[int | None, typer.Option(help="total epochs (default: the config's)")]
Bf16Opt = Annotated[
    bool | None,
    typer.Option(
        "--bf16/--no-bf16",
        help="bfloat16 autocast (default: the config's; the default config uses it where the CPU has bfloat16 hardware, and asking for it elsewhere warns that it is emulated)",
    ),
]
DeviceOpt = Annotated[str, typer.Option(help="cpu, cuda or cuda:N")]
MinutesOpt = Annotated[float | None, typer.Option(help="stop after this many minutes (resumable)")]
SeedOpt = Annotated[int | None, typer.Option(help="random seed (default: the config's)")]
ThreadsOpt = Annotated[int | None, typer.Option(help="torch CPU threads")]
LrOpt = Annotated[float | None, typer.Option(help="learning rate (default: the config's)")]
MirrorOpt = Annotated[
    bool | None,
    typer.Option(
        "--mirror/--no-mirror", help="add every clip's left/right mirror image (default: the config's)"
    ),
]
InitOpt = Annotated[
    Path | None,
    typer.Option("--init", help="start a new run from this checkpoint's weights (fine-tuning)", exists=True),
]
PatienceOpt = Annotated[
    int | None, typer.Option(help="stop after this many epochs without a better validation loss")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="override a model config field, e.g. --set decoder_width=256 (JSON values)"),
]


def _set_fields(known: list[str], overrides: list[str] | None) -> dict:
    """``--set FIELD=VALUE`` items (JSON values) as a dict, each FIELD one of ``known``."""
    fields = {}
    for item in overrides or []:
        key, sep, value = item.partition("=")
        if not sep or key not in known:
            raise typer.BadParameter(
                f"{item!r}: expected FIELD=VALUE with FIELD one of {sorted(known)}", param_hint="--set"
            )
        fields[key] = json.loads(value)
    return fields


def _patterns(text: str) -> dict[str, float]:
    """``--patterns NAME=WEIGHT,...`` as a dict (names and weights are checked by the train config)."""
    out = {}
    for item in text.split(","):
        name, sep, weight = item.strip().partition("=")
        try:
            out[name] = float(weight)
        except ValueError:
            raise typer.BadParameter(f"{item!r}: expected NAME=WEIGHT", param_hint="--patterns") from None
        if not sep:
            raise typer.BadParameter(f"{item!r}: expected NAME=WEIGHT", param_hint="--patterns")
    return out


def _model_config(name: str, overrides: list[str] | None):
    from nemf_core.model.config import ModelConfig, model_config

    cfg = model_config(name).to_dict()
    return ModelConfig.from_dict({**cfg, **_set_fields(list(cfg), overrides)})


def _run(
    kind,
    config,
    data,
    out,
    epochs,
    bf16,
    device,
    max_minutes,
    seed,
    threads,
    lr,
    overrides,
    mirror=None,
    init=None,
    patience=None,
    base=None,
) -> None:
    import torch

    from nemf_core.model.config import TRAIN_CONFIGS
    from nemf_core.training.trainer import Run, train

    if threads:
        torch.set_num_threads(threads)
    tcfg = TRAIN_CONFIGS[config]
    changes = dict(epochs=epochs, bf16=bf16, seed=seed, lr=lr, mirror=mirror, patience=patience)
    changes = {k: v for k, v in changes.items() if v is not None}
    tcfg = replace(tcfg, **changes)
    with user_errors():
        summary = train(
            Run(
                kind,
                data,
                out,
                _model_config(config, overrides),
                tcfg,
                device=device,
                max_minutes=max_minutes,
                init=init,
                base=base,
            )
        )
    keys = ("kind", "resumed_from", "epochs_done", "best_val", "stopped")
    typer.echo(json.dumps({k: summary[k] for k in keys if k in summary}))


@app.command()
def prior(
    config: ConfigOpt = "default",
    data: DataOpt = Path("cache/bandai"),
    out: OutOpt = Path("runs/prior"),
    epochs: EpochsOpt = None,
    bf16: Bf16Opt = None,
    device: DeviceOpt = "cpu",
    max_minutes: MinutesOpt = None,
    seed: SeedOpt = None,
    threads: ThreadsOpt = None,
    lr: LrOpt = None,
    overrides: SetOpt = None,
    mirror: MirrorOpt = None,
    init: InitOpt = None,
    patience: PatienceOpt = None,
) -> None:
    """Train the VAE (encoders and motion field)."""
    _run(
        "prior",
        config,
        data,
        out,
        epochs,
        bf16,
        device,
        max_minutes,
        seed,
        threads,
        lr,
        overrides,
        mirror,
        init,
        patience,
    )


@app.command()
def gmp(
    config: ConfigOpt = "default",
    data: DataOpt = Path("cache/bandai"),
    out: OutOpt = Path("runs/gmp"),
    epochs: EpochsOpt = None,
    bf16: Bf16Opt = None,
    device: DeviceOpt = "cpu",
    max_minutes: MinutesOpt = None,
    seed: SeedOpt = None,
    threads: ThreadsOpt = None,
    lr: LrOpt = None,
    overrides: SetOpt = None,
    mirror: MirrorOpt = None,
    init: InitOpt = None,
    patience: PatienceOpt = None,
) -> None:
    """Train the global motion predictor (root velocity, height, contacts from local motion)."""
    _run(
        "gmp",
        config,
        data,
        out,
        epochs,
        bf16,
        device,
        max_minutes,
        seed,
        threads,
        lr,
        overrides,
        mirror,
        init,
        patience,
    )


@app.command("keyframe-encoder")
def keyframe_encoder(
    base: Annotated[
        Path,
        typer.Option(help="checkpoint (prior and GMP) the encoder is for; they stay frozen", exists=True),
    ],
    config: ConfigOpt = "default",
    data: DataOpt = Path("cache/bandai"),
    out: OutOpt = Path("runs/keyframe_encoder"),
    epochs: EpochsOpt = None,
    bf16: Bf16Opt = None,
    device: DeviceOpt = "cpu",
    max_minutes: MinutesOpt = None,
    seed: SeedOpt = None,
    threads: ThreadsOpt = None,
    lr: LrOpt = None,
    overrides: SetOpt = None,
    mirror: MirrorOpt = None,
    init: InitOpt = None,
    patience: PatienceOpt = None,
) -> None:
    """Train the keyframe encoder (amortized in-betweening) for a trained checkpoint; OUT/best.safetensors
    holds the checkpoint with the encoder."""
    _run(
        "keyframe_encoder",
        config,
        data,
        out,
        epochs,
        bf16,
        device,
        max_minutes,
        seed,
        threads,
        lr,
        overrides,
        mirror,
        init,
        patience,
        base,
    )


@app.command("transition")
def transition(
    base: Annotated[
        Path,
        typer.Option(
            help="checkpoint whose skeleton, fill and frame rate the model is for (the output bundles it)",
            exists=True,
            dir_okay=False,
        ),
    ],
    data: DataOpt = Path("cache/bandai"),
    out: OutOpt = Path("runs/transition"),
    epochs: EpochsOpt = None,
    steps: Annotated[int | None, typer.Option(min=1, help="stop after this many steps in all")] = None,
    steps_per_epoch: Annotated[
        int | None, typer.Option(min=1, help="steps between evaluations (default: one pass over the clips)")
    ] = None,
    batch_size: Annotated[int | None, typer.Option(min=1, help="windows per step")] = None,
    lr: LrOpt = None,
    bf16: Bf16Opt = None,
    max_minutes: MinutesOpt = None,
    seed: SeedOpt = None,
    threads: ThreadsOpt = None,
    mirror: MirrorOpt = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option("--set", help="override a transition config field, e.g. --set width=128 (JSON values)"),
    ] = None,
    patterns: Annotated[
        str | None,
        typer.Option(
            help="window patterns and their weights, e.g. lafan1=0.75,every=0.15,partial=0.05,root_only=0.05"
        ),
    ] = None,
) -> None:
    """Train the transition model (in-betweening as a learned correction of interpolation) for a
    checkpoint; OUT/best.safetensors holds the checkpoint with it, OUT/log.csv the losses."""
    import torch

    from nemf_core.model.checkpoint import read_metadata
    from nemf_core.model.transition import TransitionConfig
    from nemf_core.training.transition import TransitionRun, TransitionTrainConfig, train_transition

    if threads:
        torch.set_num_threads(threads)
    with user_errors():
        fields = {"max_frames": read_metadata(base)["clip_length"]}
        fields.update(_set_fields(list(TransitionConfig().to_dict()), overrides))
        changes = dict(
            epochs=epochs,
            steps=steps,
            steps_per_epoch=steps_per_epoch,
            batch_size=batch_size,
            lr=lr,
            bf16=bf16,
            seed=seed,
            mirror=mirror,
            patterns=None if patterns is None else _patterns(patterns),
        )
        tcfg = TransitionTrainConfig(**{k: v for k, v in changes.items() if v is not None})
        summary = train_transition(
            TransitionRun(data, out, base, TransitionConfig(**fields), tcfg, max_minutes, log=typer.echo)
        )
    keys = ("resumed_from", "steps_done", "best_val", "parameters")
    fill = {"val_fill_total": summary["val_fill"]["total"], "val_fill_pose": summary["val_fill"]["pose"]}
    typer.echo(json.dumps({**{k: summary[k] for k in keys}, **fill}))


@app.command("latent-prior")
def latent_prior(
    checkpoint: Annotated[Path, typer.Option(help="checkpoint with a prior", exists=True, dir_okay=False)],
    out: Annotated[Path, typer.Option(help="checkpoint to write (may be the same file)")],
    data: DataOpt = Path("cache/bandai"),
    mirror: Annotated[
        bool, typer.Option("--mirror/--no-mirror", help="also fit to the clips' mirror images")
    ] = False,
    centres: Annotated[
        bool,
        typer.Option(
            "--centres/--gaussian",
            help="sample from a kernel density around the encodings (stored in the checkpoint) or from "
            "their Gaussian alone",
        ),
    ] = True,
    bandwidth: Annotated[
        float, typer.Option(min=0.0, help="the kernel density's noise, in units of the encodings' spread")
    ] = 0.45,
) -> None:
    """Fit the latent prior that sampling draws from (the training clips' encodings: their mean and
    covariance, and with --centres the encodings themselves, around which draws fall) and write the
    checkpoint with it."""
    from nemf_core.training.latents import add_latent_prior

    with user_errors():
        fitted = add_latent_prior(checkpoint, data, out, mirror=mirror, centres=centres, bandwidth=bandwidth)
    typer.echo(json.dumps(fitted))


@app.command()
def bundle(
    prior_ckpt: Annotated[Path, typer.Option("--prior", help="best.safetensors of a prior run", exists=True)],
    gmp_ckpt: Annotated[Path, typer.Option("--gmp", help="best.safetensors of a GMP run", exists=True)],
    out: Annotated[Path, typer.Option(help="checkpoint to write")],
    half: Annotated[
        bool, typer.Option("--half/--full", help="store weights as float16 (half the size)")
    ] = False,
    keyframe_encoder_ckpt: Annotated[
        Path | None,
        typer.Option("--keyframe-encoder", help="best.safetensors of a keyframe-encoder run", exists=True),
    ] = None,
    inbetween_iterations: Annotated[
        int | None, typer.Option(min=0, help="in-betweening iterations chosen for the keyframe encoder")
    ] = None,
    inbetween_lr: Annotated[
        float | None, typer.Option(min=0, help="in-betweening learning rate chosen for the keyframe encoder")
    ] = None,
    inbetween_contact: Annotated[
        float | None, typer.Option(min=0, help="in-betweening contact weight chosen for the keyframe encoder")
    ] = None,
) -> None:
    """Combine a prior and a GMP trained on the same dataset (and a keyframe encoder trained for them,
    with the in-betweening settings chosen for it) into one checkpoint."""
    from nemf_core.model.checkpoint import bundle_checkpoints

    chosen = dict(iterations=inbetween_iterations, lr=inbetween_lr, contact=inbetween_contact)
    with user_errors():
        path = bundle_checkpoints(
            prior_ckpt,
            gmp_ckpt,
            out,
            half=half,
            keyframe_encoder_path=keyframe_encoder_ckpt,
            inbetween={k: v for k, v in chosen.items() if v is not None},
        )
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


@app.command("add-transition")
def add_transition_command(
    checkpoint: Annotated[
        Path, typer.Option(help="checkpoint to add the transition model to", exists=True, dir_okay=False)
    ],
    transition_ckpt: Annotated[
        Path,
        typer.Option(
            "--transition",
            help="best.safetensors of a `nemf train transition` run",
            exists=True,
            dir_okay=False,
        ),
    ],
    out: Annotated[Path, typer.Option(help="checkpoint to write (may be the same file)")],
    half: Annotated[
        bool, typer.Option("--half/--full", help="store its weights as float16 (half the size)")
    ] = False,
    method: Annotated[
        str | None,
        typer.Option(help="the in-betweening method auto runs: nemf, transition or transition+nemf"),
    ] = None,
) -> None:
    """Copy a trained transition model (with its training settings and metrics) into a checkpoint of the
    same skeleton, and optionally record the in-betweening method chosen for it (what method=auto runs)."""
    from nemf_core.model.checkpoint import add_transition, load_checkpoint, set_inbetween
    from nemf_core.tasks.inbetween import METHODS

    chosen = [m for m in METHODS if m != "auto"]  # what auto may run
    with user_errors():
        if method is not None and method not in chosen:
            raise ValueError(f"--method must be one of {chosen}, got {method!r}")
        trained = load_checkpoint(transition_ckpt, parts=())
        if trained.transition is None:
            raise ValueError(f"{transition_ckpt} has no transition model")
        base = load_checkpoint(checkpoint, parts=())
        base.check_skeleton(trained.skeleton)
        meta = trained.metadata
        path = add_transition(
            checkpoint,
            trained.transition,
            out,
            half=half,
            train_config=meta.get("train_config", {}).get("transition"),
            metrics=meta.get("metrics", {}).get("transition"),
        )
        if method is not None:
            set_inbetween(path, path, {"method": method})
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


@app.command("all")
def train_all(
    data: DataOpt,
    out: OutOpt = Path("runs/model"),
    config: ConfigOpt = "default",
    epochs: EpochsOpt = None,
    bf16: Bf16Opt = None,
    device: DeviceOpt = "cpu",
    max_minutes: Annotated[float | None, typer.Option(help="minutes for each of the two networks")] = None,
    seed: SeedOpt = None,
    threads: ThreadsOpt = None,
    overrides: SetOpt = None,
) -> None:
    """Train the prior, then the GMP, then bundle them into OUT/model.safetensors (one command for new data)."""
    _run(
        "prior",
        config,
        data,
        out / "prior",
        epochs,
        bf16,
        device,
        max_minutes,
        seed,
        threads,
        None,
        overrides,
    )
    _run("gmp", config, data, out / "gmp", epochs, bf16, device, max_minutes, seed, threads, None, overrides)
    bundle(
        out / "prior" / "best.safetensors",
        out / "gmp" / "best.safetensors",
        out / "model.safetensors",
        half=False,
    )


@app.command("feature-ae")
def feature_ae(
    data: DataOpt = Path("cache/bandai"),
    out: Annotated[Path, typer.Option(help="checkpoint to write (the best validation epoch)")] = Path(
        "runs/feature_ae.safetensors"
    ),
    epochs: Annotated[int, typer.Option(min=1, help="training epochs")] = 80,
    bf16: Annotated[bool, typer.Option("--bf16/--no-bf16", help="bfloat16 autocast")] = False,
    batch_size: Annotated[int, typer.Option(min=1, help="clips per step")] = 32,
    lr: Annotated[float, typer.Option(help="peak learning rate (cosine decay)")] = 1e-3,
    max_minutes: MinutesOpt = None,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    threads: ThreadsOpt = None,
    half: Annotated[bool, typer.Option("--half/--full", help="store weights as float16")] = False,
) -> None:
    """Train the deterministic feature auto-encoder whose latents `nemf bench sample` uses for FID and diversity."""
    import torch

    from nemf_apps.fid.model import FeatureAEConfig
    from nemf_apps.fid.training import FeatureAETrainConfig, train_feature_ae
    from nemf_core.cpu import use_bf16

    if threads:
        torch.set_num_threads(threads)
    tcfg = FeatureAETrainConfig(
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        bf16=use_bf16(True, "feature-ae training") if bf16 else False,
        seed=seed,
        max_minutes=max_minutes,
    )
    with user_errors():
        summary = train_feature_ae(data, out, FeatureAEConfig(), tcfg, half=half, log=typer.echo)
    best = summary["best"]
    typer.echo(
        json.dumps(
            {
                "out": summary["out"],
                "parameters": summary["parameters"],
                "epochs_done": summary["epochs_done"],
                "minutes": round(summary["seconds"] / 60, 2),
                "best_epoch": best["epoch"],
                "val_total": best["val_total"],
                "val_local": best["val_local"],
                "val_global": best["val_global"],
            }
        )
    )
