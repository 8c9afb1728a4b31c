"""The ``paper`` GMP has the released networks' layout; DEFAULT, TINY and saved configs are unchanged."""

import numpy as np
import torch
from safetensors.torch import load_file

from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, build_networks, load_checkpoint, read_metadata
from nemf_core.model.config import DEFAULT, PAPER, TINY, ModelConfig
from nemf_core.model.skeleton_conv import ConvOutput, ConvResidual, SkeletonResidual
from nemf_core.motion.profile import SkeletonProfile
from nemf_core.motion.skeleton import Skeleton

SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
NEW_FIELDS = ("gmp_pool", "gmp_out_kernel")


def smpl_gmp(cfg: ModelConfig):
    sk = Skeleton(tuple(f"j{i}" for i in range(24)), SMPL_PARENTS, np.zeros((24, 3)), units="m")
    prof = SkeletonProfile(("j7", "j10", "j8", "j11"), (0.08, 0.04, 0.08, 0.04), (0.0,) * 4)
    return build_networks(cfg, sk, prof, None)[2]


def test_paper_gmp_pools_24_14_9_7_and_feeds_840_channels_to_its_1d_blocks():
    gmp = smpl_gmp(PAPER)
    assert gmp.joint_counts == [24, 14, 9, 7]
    assert gmp.conv_in_channels == 840
    skel = [b for b in gmp.blocks if isinstance(b, SkeletonResidual)]
    assert [b.conv.conv.out_channels // n for b, n in zip(skel, (24, 14, 9))] == [30, 60, 120]
    assert [b.conv.conv.kernel_size[0] for b in skel] == [15, 15, 15]
    convs = [b.conv for b in gmp.blocks if isinstance(b, ConvResidual)]
    assert [(c.in_channels, c.out_channels, c.kernel_size[0]) for c in convs] == [
        (840, 512, 15),
        (512, 256, 15),
        (256, 128, 15),
    ]
    assert isinstance(gmp.out, ConvOutput)
    assert (gmp.out.conv.in_channels, gmp.out.conv.kernel_size[0]) == (128, 15)
    assert gmp.out.shortcut.kernel_size[0] == 1
    y = gmp.eval().requires_grad_(False)(torch.randn(1, 32, 24, 15))
    assert y["velocity"].shape == (1, 32, 3) and y["contact_logits"].shape == (1, 32, 4)


def test_configs_saved_before_the_new_fields_build_the_networks_they_built():
    for cfg in (DEFAULT, TINY):
        old = {k: v for k, v in cfg.to_dict().items() if k not in NEW_FIELDS}
        assert ModelConfig.from_dict(old) == cfg
    old_paper = {k: v for k, v in ModelConfig().to_dict().items() if k not in NEW_FIELDS}
    gmp = smpl_gmp(ModelConfig.from_dict(old_paper))  # the earlier paper sizes: no pooling, 1x1 head
    assert gmp.joint_counts == [24, 24, 24, 24] and gmp.conv_in_channels == 2880
    assert isinstance(gmp.out, torch.nn.Conv1d) and gmp.out.kernel_size == (1,)


def test_the_bundled_checkpoint_loads_strictly_into_unchanged_default_networks():
    meta = read_metadata(DEFAULT_CHECKPOINT)
    assert not set(NEW_FIELDS) & set(meta["config"])  # saved before the fields existed
    model = load_checkpoint(None)  # strict state-dict loading
    assert model.config == DEFAULT
    saved = load_file(str(DEFAULT_CHECKPOINT))
    saved_gmp = {k.split(".", 1)[1]: v.shape for k, v in saved.items() if k.startswith("gmp.")}
    _, _, built = build_networks(DEFAULT, model.skeleton, model.profile, None)
    assert {k: v.shape for k, v in built.state_dict().items()} == saved_gmp
    assert "out.weight" in saved_gmp and isinstance(built.out, torch.nn.Conv1d)
