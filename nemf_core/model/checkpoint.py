"""Self-describing checkpoints: one safetensors file whose header carries the JSON metadata.

The metadata (``nemf`` key of the safetensors header) holds the model config, the skeleton (names,
parents, offsets), the skeleton profile, normalization statistics, fps, clip length, training data
provenance and license, validation metrics and the commit that trained it. Weights are stored under
``prior.``, ``gmp.`` and, optionally, ``keyframe_encoder.``, ``latent_prior.`` and ``transition.``; a file
may hold any of the parts. Loading reads tensors and JSON only: nothing is unpickled.

The optional transition model (``model.transition``, in-betweening in pose space) is rebuilt from the
``transition_config`` metadata (``TransitionConfig.to_dict()``: width, layers, heads, feedforward,
dropout, max_frames, key_distance_clip) with the checkpoint's skeleton (joints) and profile (contact
joints); its training settings and validation metrics sit under ``train_config["transition"]`` and
``metrics["transition"]``. :func:`add_transition` adds one to any checkpoint, ``bundle_checkpoints``
(``transition_path``) to a bundle.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from nemf_core.errors import CheckpointError, SkeletonMismatchError
from nemf_core.features.channels import feature_shapes
from nemf_core.model.config import ModelConfig
from nemf_core.model.gmp import GlobalMotionPredictor
from nemf_core.model.keyframe_encoder import KeyframeEncoder
from nemf_core.model.latent_prior import LatentGaussian
from nemf_core.model.normalizer import STAT_NAMES, Normalizer
from nemf_core.model.prior import NeMFPrior
from nemf_core.model.transition import TransitionConfig, TransitionModel
from nemf_core.motion.profile import SkeletonProfile
from nemf_core.motion.skeleton import Skeleton

FORMAT = "nemf-checkpoint"
VERSION = 1
PARTS = ("prior", "gmp")
"""The parts every task needs; a checkpoint without them is loaded only for what it has."""
OPTIONAL_PARTS = ("keyframe_encoder", "latent_prior", "transition")
"""Loaded where present: the keyframe encoder (in-betweening starts from its latents), the latent
Gaussian sampling draws from (``model.latent_prior``) and the transition model (``model.transition``,
in-betweening in pose space; loaded whatever ``parts`` asks for, as it needs no other network)."""
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "default.safetensors"


@dataclass
class NeMFModel:
    """A loaded checkpoint: the networks (frozen, eval mode) and what they need to be used."""

    config: ModelConfig
    skeleton: Skeleton
    profile: SkeletonProfile
    normalizer: Normalizer
    prior: NeMFPrior | None
    gmp: GlobalMotionPredictor | None
    metadata: dict
    keyframe_encoder: KeyframeEncoder | None = None
    latent_prior: LatentGaussian | None = None
    transition: TransitionModel | None = None

    @property
    def fps(self) -> float:
        return self.config.fps

    @property
    def clip_length(self) -> int:
        return self.config.clip_length

    def check_skeleton(self, skeleton: Skeleton) -> None:
        """Raise SkeletonMismatchError unless ``skeleton`` has the model's joints and hierarchy."""
        check_skeleton(self.skeleton, skeleton)


def check_skeleton(expected: Skeleton, skeleton: Skeleton) -> None:
    """Raise SkeletonMismatchError unless ``skeleton`` has ``expected``'s joints (in order) and parents."""
    ours = expected
    if skeleton.names != ours.names:
        missing = [n for n in ours.names if n not in skeleton.names]
        extra = [n for n in skeleton.names if n not in ours.names]
        detail = f"missing {missing}, unknown {extra}" if missing or extra else "same joints in another order"
        raise SkeletonMismatchError(
            f"the motion's skeleton ({skeleton.num_joints} joints) does not match the model's "
            f"({ours.num_joints} joints): {detail}"
        )
    if skeleton.parents != ours.parents:
        bad = [ours.names[j] for j in range(ours.num_joints) if skeleton.parents[j] != ours.parents[j]]
        raise SkeletonMismatchError(f"the motion's hierarchy differs from the model's at joints {bad}")


def build_networks(config: ModelConfig, skeleton: Skeleton, profile: SkeletonProfile, stats: dict | None):
    """(normalizer, prior, gmp) for a skeleton; statistics None gives identity normalization."""
    J, C = skeleton.num_joints, len(profile.contact_joints)
    normalizer = Normalizer(stats, feature_shapes(J))
    return (
        normalizer,
        NeMFPrior(skeleton.parents, config, normalizer),
        GlobalMotionPredictor(skeleton.parents, C, config, normalizer),
    )


def git_commit(repo: Path | None = None) -> str:
    """The current commit of the repository holding this package, with ``-dirty`` if it has changes."""
    cwd = repo or Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd, capture_output=True, text=True
        ).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def save_checkpoint(
    path: str | Path,
    metadata: dict,
    prior: NeMFPrior | None = None,
    gmp: GlobalMotionPredictor | None = None,
    keyframe_encoder: KeyframeEncoder | None = None,
    transition: TransitionModel | None = None,
) -> Path:
    """Write weights of the given parts and ``metadata`` (which must hold config, skeleton, profile, stats;
    a transition model's config is added as ``transition_config``)."""
    for key in ("config", "skeleton", "profile", "stats"):
        if key not in metadata:
            raise CheckpointError(f"checkpoint metadata needs {key!r}")
    tensors = {}
    if transition is not None:
        metadata = {**metadata, "transition_config": transition.cfg.to_dict()}
    parts = (
        ("prior", prior),
        ("gmp", gmp),
        ("keyframe_encoder", keyframe_encoder),
        ("transition", transition),
    )
    for name, module in parts:
        if module is not None:
            for k, v in module.state_dict().items():
                tensors[f"{name}.{k}"] = v.detach().to("cpu").contiguous().clone()
    meta = {
        **metadata,
        "format": FORMAT,
        "version": VERSION,
        "parts": [p for p, m in parts if m is not None],
    }
    return write_safetensors(path, tensors, meta)


def write_safetensors(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict) -> Path:
    """Write tensors with ``meta`` as the header's ``nemf`` JSON, atomically (a temporary file renamed
    over ``path``), creating the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    save_file(tensors, str(tmp), metadata={"nemf": json.dumps(meta)})
    tmp.replace(path)
    return path


def read_metadata(path: str | Path) -> dict:
    """The JSON metadata of a checkpoint, without loading its weights."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
    except Exception as exc:  # safetensors raises its own error types for non-safetensors files
        raise CheckpointError(f"{path}: not a safetensors file ({exc})") from None
    if "nemf" not in header:
        raise CheckpointError(f"{path}: a safetensors file without NeMF metadata")
    meta = json.loads(header["nemf"])
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta


def load_checkpoint(
    path: str | Path | None = None, parts: tuple[str, ...] = PARTS, device: str = "cpu"
) -> NeMFModel:
    """Load a checkpoint (the bundled default when ``path`` is None) with the requested parts (an
    integrated model, ``ModelConfig.integrated``, has no GMP and needs none)."""
    path = Path(path) if path is not None else DEFAULT_CHECKPOINT
    meta = read_metadata(path)
    if meta["config"].get("integrated"):
        parts = tuple(p for p in parts if p != "gmp")
    missing = [p for p in parts if p not in meta["parts"]]
    if missing:
        raise CheckpointError(f"{path}: has parts {meta['parts']}, not {missing}")
    config = ModelConfig.from_dict(meta["config"])
    skeleton = Skeleton.from_dict(meta["skeleton"])
    profile = SkeletonProfile.from_dict(meta["profile"])
    stats = {k: np.asarray(v, dtype=np.float32) for k, v in meta["stats"].items()}
    normalizer, prior, gmp = build_networks(config, skeleton, profile, stats)
    tensors = load_file(str(path), device=device)
    loaded = {}
    modules = [("prior", prior), ("gmp", gmp)]
    if "keyframe_encoder" in meta["parts"] and "prior" in parts:
        modules.append(("keyframe_encoder", KeyframeEncoder(skeleton.parents, config)))
        parts = (*parts, "keyframe_encoder")
    if "latent_prior" in meta["parts"] and "prior" in parts:
        centres = tensors.get("latent_prior.local_centres")
        n = 0 if centres is None else int(centres.shape[0])
        modules.append(("latent_prior", LatentGaussian(config.z_local, config.z_global, centres=n)))
        parts = (*parts, "latent_prior")
    if "transition" in meta["parts"]:
        modules.append(("transition", build_transition(meta, skeleton, profile)))
        parts = (*parts, "transition")
    for name, module in modules:
        if name in parts:
            state = {k[len(name) + 1 :]: v.float() for k, v in tensors.items() if k.startswith(name + ".")}
            module.load_state_dict(state)
            module.to(device).eval().requires_grad_(False)
            loaded[name] = module
    return NeMFModel(
        config,
        skeleton,
        profile,
        normalizer,
        loaded.get("prior"),
        loaded.get("gmp"),
        meta,
        loaded.get("keyframe_encoder"),
        loaded.get("latent_prior"),
        loaded.get("transition"),
    )


def build_transition(meta: dict, skeleton: Skeleton, profile: SkeletonProfile) -> TransitionModel:
    """An untrained transition model of the size a checkpoint's ``transition_config`` metadata names."""
    if "transition_config" not in meta:
        raise CheckpointError("a checkpoint with a transition part needs 'transition_config' metadata")
    cfg = TransitionConfig.from_dict(meta["transition_config"])
    return TransitionModel(cfg, skeleton.num_joints, len(profile.contact_joints))


def _transition_tensors(transition: TransitionModel, half: bool) -> dict[str, torch.Tensor]:
    """``transition.``-prefixed CPU copies of a transition model's weights (float16 with ``half``)."""
    out = {}
    for k, v in transition.state_dict().items():
        v = v.detach().to("cpu").contiguous().clone()
        out[f"transition.{k}"] = v.half() if half and v.is_floating_point() else v
    return out


def add_transition(
    checkpoint: str | Path,
    transition: TransitionModel,
    out: str | Path,
    half: bool = False,
    train_config: dict | None = None,
    metrics: dict | None = None,
) -> Path:
    """Write ``out``: ``checkpoint`` (every part and its metadata, unchanged) with ``transition`` as its
    transition part (replacing one it had), its config as ``transition_config``, and ``train_config``
    and ``metrics`` under ``"transition"`` in those metadata entries. ``half`` stores its weights as
    float16 (loaded back into float32). ``out`` may be ``checkpoint``."""
    meta = read_metadata(checkpoint)
    sk = Skeleton.from_dict(meta["skeleton"])
    if transition.num_joints != sk.num_joints:
        raise CheckpointError(
            f"a transition model for {transition.num_joints} joints; {checkpoint} has {sk.num_joints}"
        )
    tensors = {k: v for k, v in load_file(str(checkpoint)).items() if not k.startswith("transition.")}
    tensors.update(_transition_tensors(transition, half))
    meta["parts"] = [p for p in meta["parts"] if p != "transition"] + ["transition"]
    meta["transition_config"] = transition.cfg.to_dict()
    if train_config is not None:
        meta["train_config"] = {**meta.get("train_config", {}), "transition": train_config}
    if metrics is not None:
        meta["metrics"] = {**meta.get("metrics", {}), "transition": metrics}
    meta["commits"] = {**meta.get("commits", {}), "transition": git_commit()}
    return write_safetensors(out, tensors, meta)


def set_inbetween(checkpoint: str | Path, out: str | Path, settings: dict) -> Path:
    """Write ``out``: ``checkpoint`` with ``settings`` merged into its ``inbetween`` metadata (the
    in-betweening choices ``tasks.inbetween`` reads: ``method`` for ``method='auto'``, iterations, lr,
    contact). ``out`` may be ``checkpoint``."""
    meta = read_metadata(checkpoint)
    meta["inbetween"] = {**meta.get("inbetween", {}), **settings}
    return write_safetensors(out, load_file(str(checkpoint)), meta)


def stats_to_json(stats: dict[str, np.ndarray]) -> dict[str, list]:
    """Normalization statistics as JSON lists, checked to hold every feature the networks normalize."""
    missing = [f"{n}_{s}" for n in STAT_NAMES for s in ("mean", "std") if f"{n}_{s}" not in stats]
    if missing:
        raise CheckpointError(f"normalization statistics lack {missing}")
    return {k: np.asarray(v).tolist() for k, v in stats.items()}


def _same(a, b, tol: float = 1e-9) -> bool:
    """Equal JSON values, numbers within ``tol`` relative (two builds of one dataset can differ in the
    last bits of a float, e.g. a standing height summed in another order)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], tol) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, float | int) and isinstance(b, float | int):
        return abs(a - b) <= tol * max(1.0, abs(a), abs(b))
    return a == b


def _bundled_transition(path: str | Path, meta: dict) -> dict[str, torch.Tensor]:
    """The ``transition.`` tensors of checkpoint ``path``, checked against a bundle's metadata ``meta``,
    which takes its transition config, training settings and metrics."""
    c = read_metadata(path)
    if "transition" not in c["parts"]:
        raise CheckpointError(f"{path} has no transition model")
    for key in ("skeleton", "profile", "stats", "fps", "clip_length"):
        if not _same(c[key], meta[key]):
            raise CheckpointError(f"{path}: its transition model was trained for another {key}")
    meta["transition_config"] = c["transition_config"]
    for key in ("metrics", "train_config", "commits"):
        if "transition" in c.get(key, {}):
            meta[key] = {**meta.get(key, {}), "transition": c[key]["transition"]}
    return {k: v for k, v in load_file(str(path)).items() if k.startswith("transition.")}


def bundle_checkpoints(
    prior_path: str | Path,
    gmp_path: str | Path,
    out: str | Path,
    half: bool = False,
    keyframe_encoder_path: str | Path | None = None,
    inbetween: dict | None = None,
    transition_path: str | Path | None = None,
) -> Path:
    """One checkpoint with the prior of one file and the GMP of another, which must share skeleton,
    statistics and config (except the GMP's own sizes, ``gmp_*``, taken from the GMP's file); metadata merges their training configs and metrics.
    ``keyframe_encoder_path``: a checkpoint whose keyframe encoder joins the bundle (it must have been
    trained on this prior: its file's prior weights must equal the bundle's); ``inbetween``: the
    in-betweening settings chosen for it (``tasks.inbetween.INBETWEEN_SETTINGS``: iterations, lr,
    contact), stored as the ``inbetween`` metadata; ``transition_path``: a checkpoint whose transition
    model joins the bundle (it must share the bundle's skeleton, profile and statistics, which its fill
    reads). ``half`` stores network
    weights as float16 (half the size; they are loaded back into float32), normalization buffers as float32."""
    a, b = read_metadata(prior_path), read_metadata(gmp_path)
    if "prior" not in a["parts"] or "gmp" not in b["parts"]:
        raise CheckpointError("--prior needs a checkpoint with a prior, --gmp one with a GMP")
    for key in ("skeleton", "profile", "stats", "fps", "clip_length"):
        if not _same(a[key], b[key]):
            raise CheckpointError(
                f"the two checkpoints differ in {key}; train both on the same dataset and config"
            )
    prior_cfg = {k: v for k, v in a["config"].items() if not k.startswith("gmp_")}
    gmp_cfg = {k: v for k, v in b["config"].items() if k.startswith("gmp_")}
    if prior_cfg != {k: v for k, v in b["config"].items() if not k.startswith("gmp_")}:
        raise CheckpointError(
            "the two checkpoints differ in config outside the GMP's sizes; train both with the same config"
        )
    meta = {
        **a,
        "config": {**prior_cfg, **gmp_cfg},
        "train_config": {**a["train_config"], **b["train_config"]},
        "metrics": {**a["metrics"], **b["metrics"]},
        "commits": {"prior": a["commit"], "gmp": b["commit"]},
        "commit": git_commit(),
    }
    tensors = {k: v for k, v in load_file(str(prior_path)).items() if k.startswith("prior.")}
    tensors.update({k: v for k, v in load_file(str(gmp_path)).items() if k.startswith("gmp.")})
    parts = list(PARTS)
    if keyframe_encoder_path is not None:
        c = read_metadata(keyframe_encoder_path)
        if "keyframe_encoder" not in c["parts"]:
            raise CheckpointError(f"{keyframe_encoder_path} has no keyframe encoder")
        enc = load_file(str(keyframe_encoder_path))
        for k, v in tensors.items():
            if k.startswith("prior.") and not torch.allclose(enc[k].float(), v.float(), atol=1e-3):
                raise CheckpointError(f"{keyframe_encoder_path}: its encoder was trained on another prior")
        tensors.update({k: v for k, v in enc.items() if k.startswith("keyframe_encoder.")})
        meta["metrics"] = {
            **meta["metrics"],
            **{k: v for k, v in c["metrics"].items() if k == "keyframe_encoder"},
        }
        meta["train_config"] = {
            **meta["train_config"],
            **{k: v for k, v in c["train_config"].items() if k == "keyframe_encoder"},
        }
        meta["inbetween"] = {**c.get("inbetween", {}), **(inbetween or {})}
        parts.append("keyframe_encoder")
    elif inbetween:
        raise CheckpointError("in-betweening settings belong with a keyframe encoder (--keyframe-encoder)")
    if transition_path is not None:
        tensors.update(_bundled_transition(transition_path, meta))
        parts.append("transition")
    if half:
        tensors = {
            k: v.half() if v.is_floating_point() and ".normalizer." not in k else v
            for k, v in tensors.items()
        }
    meta.update(format=FORMAT, version=VERSION, parts=parts, weights_dtype="float16" if half else "float32")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(out), metadata={"nemf": json.dumps(meta)})
    return out
