"""Synthesis benchmark (docs/benchmarks.md section 4): FID, diversity and foot skating of motions sampled from the prior.

Features: the latent z of the feature auto-encoder (``nemf_apps.fid.model``), trained apart from
the prior, of a clip's local and global features. A sample's features are computed from its decoded
motion (local rotations from the field, translation from the GMP) exactly as the dataset computes a
clip's (``compute_features``), so samples and data go through the same path into the auto-encoder.

For seed s = 0 .. seeds - 1: ``count`` latents from N(0, I) (``sample_latents`` with seed s) and
``count`` random test clips (a permutation seeded with s). Reported over seeds, as mean and standard
deviation:

- FID of the samples against the test clips, and, to read it by, of ``count`` random training and
  validation clips against the same test clips, and of two disjoint random halves of the test split
  against each other (the floor at this sample size; each half has at most ``count`` clips). The same
  against ``count`` random training clips, the distribution the prior was fitted to (the splits hold
  different motion groups, so train and test differ more than two halves of one split);
- diversity (mean feature distance between two random halves) of the samples and of the test clips;
- foot skating (cm per frame, docs/benchmarks.md section 5, the profile's ankle and toe thresholds) of the
  samples and of the test clips, from world joint positions;
- mean horizontal root speed (m/s; the two axes other than the skeleton's up axis, frame-to-frame root
  displacement times fps, averaged over all frames of all clips) of the samples and of the test clips,
  and the ratio of the samples' mean to the test clips'.
"""

from __future__ import annotations

import numpy as np
import torch

from nemf_apps.bench.frechet import diversity, frechet_distance
from nemf_apps.bench.metrics import foot_indices, foot_skating
from nemf_apps.fid.checkpoint import FeatureAE
from nemf_core.data.dataset import DatasetFolder
from nemf_core.features.representation import compute_features
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.decoding import decode_tensors
from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.motion.ops import up_index
from nemf_core.rotations import quat_to_matrix
from nemf_core.tasks.sample import sample_latents
from nemf_core.training.data import load_clips

FEATURE_KEYS = ("local", "root_orientation", "root_velocity", "root_height")


def world_positions(
    model: NeMFModel, local_rotmats: torch.Tensor, root_positions: torch.Tensor
) -> torch.Tensor:
    """World joint positions (B, T, J, 3) in metres of local rotations (B, T, J, 3, 3) and root positions (B, T, 3)."""
    offsets = torch.as_tensor(model.skeleton.offsets, dtype=local_rotmats.dtype)
    return forward_kinematics(local_rotmats, root_positions, offsets, model.skeleton.parents)[1]


def skating(model: NeMFModel, positions: torch.Tensor) -> torch.Tensor:
    """Foot skating (B,) in cm per frame of world positions (B, T, J, 3) in metres, the profile's thresholds."""
    prof = model.profile
    return foot_skating(
        positions, foot_indices(model.skeleton, prof), prof.contact_heights, model.skeleton.up_axis
    )


def root_speed(root_positions: torch.Tensor, fps: float, up_axis: str) -> torch.Tensor:
    """Mean horizontal root speed (B,) in m/s of root positions (B, T, 3) in metres, T >= 2: the norm of the
    frame-to-frame displacement on the two axes other than ``up_axis``, times ``fps``, averaged over frames."""
    horizontal = [i for i in range(3) if i != up_index(up_axis)]
    step = root_positions[:, 1:, horizontal] - root_positions[:, :-1, horizontal]
    return step.norm(dim=-1).mean(dim=1) * fps


def speed(model: NeMFModel, positions: torch.Tensor) -> torch.Tensor:
    """Mean horizontal root speed (B,) in m/s of world joint positions (B, T, J, 3) in metres (joint 0, the root)."""
    return root_speed(positions[:, :, 0], model.fps, model.skeleton.up_axis)


def sample_clips(model: NeMFModel, count: int, seed: int) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """``count`` prior samples of seed ``seed``: their features (FEATURE_KEYS, each (count, T, ...)) and
    world joint positions (count, T, J, 3) in metres."""
    z_l, z_g = sample_latents(model, count, seed)
    with torch.no_grad():
        local_R, root = decode_tensors(model, z_l, z_g)
    feats = compute_features(local_R, root, model.skeleton, model.profile, model.fps).as_dict()
    return {k: feats[k] for k in FEATURE_KEYS}, world_positions(model, local_R, root)


def split_data(
    model: NeMFModel, feature_ae: FeatureAE, dataset: DatasetFolder, split: str, positions: bool
) -> dict[str, torch.Tensor]:
    """A split's auto-encoder features ``z`` (N, latent) and, with ``positions``, world joint positions
    ``positions`` (N, T, J, 3) in metres of its full clips."""
    clips = load_clips(dataset, split)
    out = {"z": feature_ae.features({k: clips[k] for k in FEATURE_KEYS})}
    if positions:
        q = torch.from_numpy(np.array(dataset.clips(split)["rotations"], dtype=np.float32))  # (N, T, J, 4)
        out["positions"] = world_positions(model, quat_to_matrix(q), clips["root_positions"])
    return out


def _mean_std(values: list[float]) -> dict[str, float]:
    t = torch.tensor(values, dtype=torch.float64)
    return {"mean": float(t.mean()), "std": float(t.std()) if len(values) > 1 else 0.0}


def check_compatible(model: NeMFModel, feature_ae: FeatureAE, dataset: DatasetFolder) -> None:
    """Raise ValueError unless the model, the auto-encoder and the dataset share skeleton, clip length and fps."""
    model.check_skeleton(dataset.skeleton)
    feature_ae.check_skeleton(dataset.skeleton)
    lengths = {
        "model": (model.clip_length, model.fps),
        "feature auto-encoder": (feature_ae.config.clip_length, feature_ae.config.fps),
        "dataset": (dataset.clip_length, dataset.fps),
    }
    if len(set(lengths.values())) > 1:
        raise ValueError(f"clip length and fps differ: {lengths}")


SPLITS = ("train", "val", "test")


def _pick(n: int, count: int, gen: torch.Generator) -> torch.Tensor:
    """``count`` random indices of n."""
    return torch.randperm(n, generator=gen)[:count]


def _halves(n: int, count: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Two disjoint random index sets of n, each of min(count, n // 2)."""
    half = min(count, n // 2)
    order = torch.randperm(n, generator=gen)
    return order[:half], order[half : 2 * half]


def benchmark_sampling(
    model: NeMFModel,
    feature_ae: FeatureAE,
    dataset: DatasetFolder,
    count: int = 100,
    seeds: int = 20,
    reference: str = "test",
) -> dict:
    """The synthesis figures (see the module docstring) as mean and std over seeds, plus the sizes used.

    ``fid`` maps ``<set>_vs_<ref>`` to its statistics, for the sets ``samples`` and each split with at
    least ``count`` clips, and the references ``reference`` and ``train`` (``count`` random clips of
    each); a split against itself compares two disjoint random subsets of min(count, N // 2) clips.
    ``diversity``, ``foot_skating_cm`` and ``root_speed`` (m/s) map ``samples`` and ``reference`` (the
    seed's ``count`` reference clips) to theirs; ``root_speed_ratio`` is the samples' mean root speed over
    the reference clips' (None where theirs is 0).
    """
    check_compatible(model, feature_ae, dataset)
    sizes = {s: int(dataset.manifest["clips"].get(s, 0)) for s in SPLITS}
    if reference not in SPLITS or sizes[reference] < count:
        raise ValueError(
            f"the reference split {reference!r} needs at least {count} clips; the dataset has {sizes}"
        )
    data = {
        s: split_data(model, feature_ae, dataset, s, positions=s == reference)
        for s in SPLITS
        if sizes[s] >= 2
    }
    refs = [r for r in dict.fromkeys((reference, "train")) if sizes[r] >= count]
    rows: dict[str, list[float]] = {}
    for seed in range(seeds):
        gen = torch.Generator().manual_seed(seed)
        picks = {s: _pick(sizes[s], count, gen) for s in data if sizes[s] >= count}
        feats, positions = sample_clips(model, count, seed)
        sets = {"samples": feature_ae.features(feats), **{s: data[s]["z"][i] for s, i in picks.items()}}
        values = {}
        for r in refs:
            for name, x in sets.items():
                if name == r:
                    a, b = _halves(sizes[r], count, gen)
                    values[f"fid/{r}_vs_{r}"] = frechet_distance(data[r]["z"][a], data[r]["z"][b])
                else:
                    values[f"fid/{name}_vs_{r}"] = frechet_distance(x, sets[r])
        values["diversity/samples"] = diversity(sets["samples"], gen)
        values[f"diversity/{reference}"] = diversity(sets[reference], gen)
        values["foot_skating_cm/samples"] = float(skating(model, positions).mean())
        ref_positions = data[reference]["positions"][picks[reference]]
        values[f"foot_skating_cm/{reference}"] = float(skating(model, ref_positions).mean())
        values["root_speed/samples"] = float(speed(model, positions).mean())
        values[f"root_speed/{reference}"] = float(speed(model, ref_positions).mean())
        for k, v in values.items():
            rows.setdefault(k, []).append(v)
    out: dict = {
        "count": count,
        "seeds": seeds,
        "reference": reference,
        "references": refs,
        "clips": sizes,
        "halves": {r: min(count, sizes[r] // 2) for r in refs},
        "feature_dim": feature_ae.config.latent,
    }
    for key, values in rows.items():
        group, name = key.split("/")
        out.setdefault(group, {})[name] = _mean_std(values)
    speeds = out["root_speed"]
    ref_speed = speeds[reference]["mean"]
    out["root_speed_ratio"] = speeds["samples"]["mean"] / ref_speed if ref_speed > 0 else None
    return out
