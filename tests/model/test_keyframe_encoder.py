import torch

from nemf_core.model.checkpoint import load_checkpoint, save_checkpoint
from nemf_core.model.keyframe_encoder import KeyframeEncoder, keyframe_latents
from nemf_core.tasks.common import encode


def _clips(model, B=2, seed=0):
    from nemf_core.rotations import axis_angle_to_matrix

    g = torch.Generator().manual_seed(seed)
    L, J = model.clip_length, model.skeleton.num_joints
    R = axis_angle_to_matrix(0.3 * torch.randn(B, L, J, 3, generator=g))
    p = torch.cumsum(0.01 * torch.randn(B, L, 3, generator=g), dim=1)
    return R, p


def test_a_warm_started_encoder_gives_the_priors_encoding_whatever_the_masks(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    enc = KeyframeEncoder.from_prior(model.prior, model.skeleton.parents)
    R, p = _clips(model)
    L, J = model.clip_length, model.skeleton.num_joints
    g = torch.Generator().manual_seed(1)
    masks = (torch.rand(2, L, J, generator=g) < 0.5, torch.rand(2, L, generator=g) < 0.5, torch.ones(2, L))
    with torch.no_grad():
        z_l, z_g = keyframe_latents(model, R, p, *masks, encoder=enc)
    ref_l, ref_g = encode(model, R, p)
    torch.testing.assert_close(z_l, ref_l, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(z_g, ref_g, atol=1e-5, rtol=1e-5)
    # the masks are inputs: once the new channels carry weight, they change the latents
    with torch.no_grad():
        for block in (enc.local_encoder.blocks[0], enc.root_encoder.blocks[0]):
            for prm in block.parameters():
                prm.add_(0.05 * torch.randn(prm.shape, generator=g))
        a = keyframe_latents(model, R, p, *masks, encoder=enc)[0]
        b = keyframe_latents(model, R, p, torch.ones_like(masks[0]), *masks[1:], encoder=enc)[0]
    assert (a - b).abs().max() > 1e-4


def test_clip_by_clip_latents_do_not_depend_on_the_batch(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    enc = KeyframeEncoder.from_prior(model.prior, model.skeleton.parents)
    R, p = _clips(model, B=3)
    L, J = model.clip_length, model.skeleton.num_joints
    masks = (torch.ones(3, L, J), torch.ones(3, L), torch.ones(3, L))
    with torch.no_grad():
        together = keyframe_latents(model, R, p, *masks, encoder=enc)
        alone = keyframe_latents(model, R[1:2], p[1:2], *(m[1:2] for m in masks), encoder=enc)
    assert torch.equal(together[0][1:2], alone[0]) and torch.equal(together[1][1:2], alone[1])


def test_a_checkpoint_with_a_keyframe_encoder_loads_it_and_one_without_still_loads(tiny_checkpoint, tmp_path):
    model = load_checkpoint(tiny_checkpoint)
    assert model.keyframe_encoder is None
    enc = KeyframeEncoder.from_prior(model.prior, model.skeleton.parents)
    path = save_checkpoint(tmp_path / "k.safetensors", model.metadata, model.prior, model.gmp, enc)
    loaded = load_checkpoint(path)
    assert loaded.keyframe_encoder is not None and not loaded.keyframe_encoder.training
    for (k, a), (_, b) in zip(enc.state_dict().items(), loaded.keyframe_encoder.state_dict().items()):
        assert torch.equal(a, b), k
    assert load_checkpoint(path, parts=("gmp",)).keyframe_encoder is None
