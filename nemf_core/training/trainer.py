"""The training loop for the prior and the GMP: validation each epoch, best checkpoint kept, resumable,
seeded, CSV log and loss curves, optional bf16 autocast and DistributedDataParallel (torchrun).

Files in the run folder:
    state.pt         the latest epoch's weights, optimizer and RNG state (tensors only; loaded with
                     ``weights_only=True``), for resuming
    best.safetensors the checkpoint of the epoch with the lowest validation loss
    log.csv          one row per epoch: losses, KL weight, seconds
    curves.png       training and validation loss per epoch
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from nemf_core.cpu import use_bf16
from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import build_networks, git_commit, save_checkpoint, stats_to_json
from nemf_core.model.config import ModelConfig, TrainConfig
from nemf_core.training.data import iterate_batches, load_clips
from nemf_core.training.keyframes import KeyframeStep, warm_started
from nemf_core.training.losses import gmp_losses, integrated_losses, kl_divergence, kl_weight, prior_losses

KINDS = ("prior", "gmp", "keyframe_encoder")


@dataclass
class Run:
    kind: str
    data: Path
    out: Path
    model: ModelConfig
    train: TrainConfig
    device: str = "cpu"
    max_minutes: float | None = None
    progress: bool = True
    init: Path | None = None
    """A checkpoint whose weights of this kind start a new run (fine-tuning); ignored when resuming."""
    base: Path | None = None
    """For the keyframe encoder: the checkpoint (prior and GMP, frozen) it is trained for."""


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return (int(os.environ.get("RANK", "0")), world) if world > 1 else (0, 1)


def _base_model(run: Run, dataset: DatasetFolder):
    """The frozen checkpoint a keyframe encoder is trained for, checked against the dataset."""
    from nemf_core.model.checkpoint import load_checkpoint

    if run.base is None:
        raise ValueError("training a keyframe encoder needs the checkpoint it is for (--base)")
    base = load_checkpoint(run.base, device=run.device)
    base.check_skeleton(dataset.skeleton)
    if ModelConfig.from_dict(base.metadata["config"]) != run.model:
        raise ValueError(f"{run.base} has another model config than this run's (--config/--set)")
    return base


def _load_init(module: torch.nn.Module, run: Run) -> None:
    """Start from the ``run.kind`` weights of ``run.init``, which must have this run's config, or, for an
    integrated prior (``ModelConfig.integrated``), the config of the separate prior it grows from: its
    extra inputs and outputs (the root encoder's velocity and height channels, zero; the global head's
    velocity and height rows, as initialized) are added to the separate prior's weights."""
    from safetensors.torch import load_file

    from nemf_core.model.checkpoint import read_metadata

    meta = read_metadata(run.init)
    if run.kind not in meta["parts"]:
        raise ValueError(f"{run.init} has no {run.kind} to start from (parts {meta['parts']})")
    theirs = ModelConfig.from_dict(meta["config"])
    grows = run.kind == "prior" and run.model.integrated and not theirs.integrated
    if (replace(theirs, integrated=True) if grows else theirs) != run.model:
        raise ValueError(f"{run.init} was trained with another model config than this run's")
    prefix = run.kind + "."
    state = {k[len(prefix) :]: v.float() for k, v in load_file(str(run.init)).items() if k.startswith(prefix)}
    if grows:
        own = module.state_dict()
        for key, value in state.items():
            if own[key].shape != value.shape:  # a wider input (dim 1) or output (dim 0)
                grown = own[key].clone() if key.startswith("field.global_head") else own[key].zero_()
                grown[tuple(slice(0, n) for n in value.shape)] = value
                state[key] = grown
    module.load_state_dict(state)


def _weighted_total(kind: str, terms: dict[str, torch.Tensor], cfg: TrainConfig) -> torch.Tensor:
    if kind == "prior":
        total = cfg.lambda_rot * terms["rot"] + cfg.lambda_ori * terms["ori"] + cfg.lambda_pos * terms["pos"]
        if "vel" in terms:  # an integrated model: the GMP's terms too
            total = total + (
                cfg.gmp_lambda_vel * terms["vel"]
                + cfg.gmp_lambda_trans * terms["trans"]
                + cfg.gmp_lambda_height * terms["height"]
            )
        return total
    if kind == "keyframe_encoder":
        return (
            cfg.lambda_rot * terms["rot"]
            + cfg.lambda_ori * terms["ori"]
            + cfg.lambda_pos * terms["pos"]
            + cfg.gmp_lambda_trans * terms["trans"]
        )
    return (
        cfg.gmp_lambda_vel * terms["vel"]
        + cfg.gmp_lambda_trans * terms["trans"]
        + cfg.gmp_lambda_height * terms["height"]
        + cfg.gmp_lambda_contact * terms["contact"]
    )


class _Step:
    """Forward pass and loss terms of one kind of network on a batch."""

    def __init__(self, run: Run, dataset: DatasetFolder, module: torch.nn.Module):
        self.run, self.module = run, module
        sk = dataset.skeleton
        self.parents, self.fps, self.up = sk.parents, dataset.fps, sk.up_axis
        self.offsets = torch.as_tensor(sk.offsets, dtype=torch.float32, device=run.device)
        inner = getattr(module, "module", module)  # under DistributedDataParallel
        self.normalizer = getattr(inner, "normalizer", None)

    def terms(self, batch: dict[str, torch.Tensor], sample: bool) -> dict[str, torch.Tensor]:
        cfg = self.run.train
        with torch.autocast(self.run.device.split(":")[0], dtype=torch.bfloat16, enabled=cfg.bf16):
            if self.run.kind == "prior":
                rot6, root6, mu_l, lv_l, mu_g, lv_g = self.module(
                    batch["local"],
                    batch["root_orientation"],
                    sample=sample,
                    root_velocity=batch["root_velocity"],
                    root_height=batch["root_height"],
                )
            else:
                out = self.module(batch["local"])
        if self.run.kind == "prior":
            terms = prior_losses(rot6, root6[..., :6], batch, self.offsets, self.parents)
            if self.run.model.integrated:
                terms.update(integrated_losses(root6[..., 6:], batch, self.normalizer, self.fps, self.up))
            terms["kl"] = kl_divergence(mu_l.float(), lv_l.float()) + kl_divergence(
                mu_g.float(), lv_g.float()
            )
        else:
            terms = gmp_losses(out, batch, self.fps, self.up)
        return terms


def training_optimizer(module: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Adam:
    """Adam on the module's parameters with the config's learning rate and weight decay, as one fused
    kernel per step (the default on a CPU loops over the parameters, several operations each;
    docs/results/speed.md#training gives ``nemf bench train-speed``'s figures before and after)."""
    return torch.optim.Adam(module.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)


def _epochs_since_best(rows: list[dict]) -> int:
    """Epochs since the one with the lowest validation loss (0 when the last epoch is the best)."""
    vals = [r["val_total"] for r in rows]
    return len(vals) - 1 - vals.index(min(vals)) if vals else 0


def _to(batch: dict[str, torch.Tensor], device: str) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def evaluate(step: _Step, clips: dict[str, torch.Tensor], batch_size: int) -> dict[str, float]:
    """Mean loss terms over a split (prior: latent means, no sampling), plus ``total``."""
    sums: dict[str, float] = {}
    n = 0
    if hasattr(step, "reset"):
        step.reset()
    step.module.eval()
    with torch.no_grad():
        for batch in iterate_batches(clips, batch_size, drop_last=False):
            b = next(iter(batch.values())).shape[0]
            terms = step.terms(_to(batch, step.run.device), sample=False)
            terms["total"] = _weighted_total(step.run.kind, terms, step.run.train)
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v) * b
            n += b
    step.module.train()
    return {k: v / max(n, 1) for k, v in sums.items()}


def _metadata(run: Run, dataset: DatasetFolder, metrics: dict, base=None) -> dict:
    if base is not None:  # the keyframe encoder: the base checkpoint's metadata, with this run's added
        meta = dict(base.metadata)
        meta["train_config"] = {**meta.get("train_config", {}), run.kind: run.train.to_dict()}
        meta["metrics"] = {**meta.get("metrics", {}), run.kind: metrics}
        meta["commits"] = {**meta.get("commits", {}), run.kind: git_commit()}
        meta["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        return meta
    manifest = dataset.manifest
    from nemf_core.adapters import bandai

    data = {
        "dataset": str(dataset.path.resolve()),
        "source": manifest["source"],
        "adapter": manifest["adapter"],
        "clips": manifest["clips"],
        "split_rule": manifest["split_rule"],
    }
    if manifest["adapter"] == bandai.BandaiNamcoAdapter.name:
        data.update(
            name="Bandai Namco Research Motion Dataset",
            attribution=bandai.ATTRIBUTION,
            license=bandai.LICENSE,
        )
    return {
        "config": run.model.to_dict(),
        "train_config": {run.kind: run.train.to_dict()},
        "skeleton": dataset.skeleton.to_dict(),
        "profile": dataset.profile.to_dict(),
        "stats": stats_to_json(dataset.stats),
        "fps": dataset.fps,
        "clip_length": dataset.clip_length,
        "data": data,
        "license": data.get("license", "see the training data's license"),
        "metrics": {run.kind: metrics},
        "initialized_from": {run.kind: str(run.init)} if run.init is not None else {},
        "commit": git_commit(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_log(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def plot_curves(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    epochs = [r["epoch"] for r in rows]
    ax.plot(epochs, [r["train_total"] for r in rows], label="train")
    ax.plot(epochs, [r["val_total"] for r in rows], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("weighted reconstruction loss")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def training_bf16(requested: bool | None, device: str) -> bool:
    """Whether a run on ``device`` uses bfloat16 autocast: on the CPU only where it has bfloat16 hardware
    unless asked for (``nemf_core.cpu.use_bf16``, which warns then); on a GPU as asked, None meaning yes."""
    if not device.startswith("cpu"):
        return True if requested is None else requested
    return use_bf16(requested, "training")


def train(run: Run) -> dict:
    """Train (or resume) one network; returns a summary with the best validation metrics."""
    if run.kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {run.kind!r}")
    rank, world = _dist_info()
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("gloo" if run.device == "cpu" else "nccl")
    if run.device.startswith("cuda") and world > 1:
        run.device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
        torch.cuda.set_device(run.device)
    run.train = replace(run.train, bf16=training_bf16(run.train.bf16, run.device))
    cfg = run.train
    torch.manual_seed(cfg.seed)
    dataset = DatasetFolder(run.data)
    if dataset.clip_length != run.model.clip_length or dataset.fps != run.model.fps:
        raise ValueError(
            f"dataset clips are {dataset.clip_length} frames at {dataset.fps} fps; the model config wants "
            f"{run.model.clip_length} at {run.model.fps}"
        )
    train_clips, val_clips = load_clips(dataset, "train", mirror=cfg.mirror), load_clips(dataset, "val")
    base = None
    if run.kind == "keyframe_encoder":
        base = _base_model(run, dataset)
        module = warm_started(base).to(run.device)
    else:
        _, prior, gmp = build_networks(run.model, dataset.skeleton, dataset.profile, dataset.stats)
        module = (prior if run.kind == "prior" else gmp).to(run.device)
    if run.init is not None and not (run.out / "state.pt").exists():
        _load_init(module, run)
    optimizer = training_optimizer(module, cfg)
    out = run.out
    out.mkdir(parents=True, exist_ok=True)
    state_path, best_path = out / "state.pt", out / "best.safetensors"
    rows: list[dict] = []
    start_epoch, best = 0, float("inf")
    gen = torch.Generator().manual_seed(cfg.seed)
    if state_path.exists():
        state = torch.load(state_path, map_location=run.device, weights_only=True)
        if state.get("model_config") != json.dumps(run.model.to_dict()):
            raise ValueError(f"{out} holds a run with another model config; use a new --out folder")
        module.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        gen.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        start_epoch, best = int(state["epoch"]), float(state["best"])
        rows = [dict(zip(state["log_keys"], map(float, r))) for r in state["log_rows"].tolist()]
        for r in rows:
            r["epoch"] = int(r["epoch"])
    net = DistributedDataParallel(module) if world > 1 else module
    if base is not None:
        step, eval_step = KeyframeStep(run, base, net), KeyframeStep(run, base, module)
    else:
        step, eval_step = _Step(run, dataset, net), _Step(run, dataset, module)
    steps_per_epoch = max(
        1, len(list(range(0, train_clips["local"].shape[0] - cfg.batch_size + 1, cfg.batch_size))) // world
    )
    began = time.monotonic()
    summary = {"kind": run.kind, "resumed_from": start_epoch, "best_val": best}
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.monotonic()
        sums, n = {}, 0
        batches = iterate_batches(train_clips, cfg.batch_size, gen, rank, world)
        bar = tqdm(
            batches,
            total=steps_per_epoch,
            desc=f"{run.kind} epoch {epoch + 1}/{cfg.epochs}",
            disable=not run.progress or rank,
            mininterval=5.0,
            leave=False,
        )
        for i, batch in enumerate(bar):
            terms = step.terms(_to(batch, run.device), sample=True)
            loss = _weighted_total(run.kind, terms, cfg)
            w_kl = kl_weight(epoch + i / steps_per_epoch, cfg) if run.kind == "prior" else 0.0
            if run.kind == "prior":
                loss = loss + w_kl * terms["kl"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            terms["total"] = _weighted_total(run.kind, terms, cfg)
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            n += 1
        val = evaluate(eval_step, val_clips, cfg.batch_size)
        row = {
            "epoch": epoch + 1,
            **{f"train_{k}": v / max(n, 1) for k, v in sums.items()},
            **{f"val_{k}": v for k, v in val.items()},
        }
        row.update(
            kl_weight=kl_weight(epoch + 1, cfg) if run.kind == "prior" else 0.0, seconds=time.monotonic() - t0
        )
        rows.append(row)
        if rank == 0:
            if val["total"] < best:
                best = val["total"]
                metrics = {
                    "epoch": epoch + 1,
                    **{f"val_{k}": v for k, v in val.items()},
                    "train_seconds": sum(r["seconds"] for r in rows),
                }
                if base is not None:
                    parts = {"prior": base.prior, "gmp": base.gmp, run.kind: module}
                else:
                    parts = {run.kind: module}
                save_checkpoint(best_path, _metadata(run, dataset, metrics, base), **parts)
            keys = list(rows[-1].keys())
            torch.save(
                {
                    "model": module.state_dict(),
                    "model_config": json.dumps(run.model.to_dict()),
                    "optimizer": optimizer.state_dict(),
                    "generator": gen.get_state(),
                    "torch_rng": torch.get_rng_state(),
                    "epoch": epoch + 1,
                    "best": best,
                    "log_keys": keys,
                    "log_rows": torch.tensor(
                        [[float(r.get(k, float("nan"))) for k in keys] for r in rows], dtype=torch.float64
                    ),
                },
                state_path.with_suffix(".tmp"),
            )
            state_path.with_suffix(".tmp").replace(state_path)
            write_log(out / "log.csv", rows)
            plot_curves(
                rows, out / "curves.png", f"{run.kind}: {run.model.decoder_width}-wide, bf16={cfg.bf16}"
            )
            if run.progress:
                tqdm.write(
                    f"{run.kind} epoch {epoch + 1}: train {row['train_total']:.4f} val {val['total']:.4f} "
                    f"(best {best:.4f}) {row['seconds']:.0f}s"
                )
        if run.max_minutes is not None and (time.monotonic() - began) / 60 >= run.max_minutes:
            break
        if cfg.patience is not None and _epochs_since_best(rows) >= cfg.patience:
            summary["stopped"] = f"no better validation loss in {cfg.patience} epochs"
            break
    summary.update(
        best_val=best, epochs_done=rows[-1]["epoch"] if rows else 0, last=rows[-1] if rows else None
    )
    if world > 1:
        dist.barrier()
    return summary
