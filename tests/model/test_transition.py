import pytest
import torch

from nemf_core.errors import TaskInputError
from nemf_core.model.checkpoint import add_transition, bundle_checkpoints, load_checkpoint, save_checkpoint
from nemf_core.model.fill import slerp_fill_tensors
from nemf_core.model.transition import (
    TINY_TRANSITION,
    TransitionConfig,
    TransitionModel,
    input_channels,
    key_distances,
    transition_fill,
)
from nemf_core.rotations import axis_angle_to_matrix, matrix_to_quat


def _net(model, cfg=TINY_TRANSITION, seed=0, scale=0.05):
    """A transition model for ``model``'s skeleton whose output layer is not zero (so it corrects)."""
    torch.manual_seed(seed)
    net = TransitionModel(cfg, model.skeleton.num_joints, len(model.profile.contact_joints))
    with torch.no_grad():
        net.head.weight.normal_(0.0, scale)
        net.head.bias.normal_(0.0, scale)
    return net.eval()


def _keys(model, B=3, T=40, seed=0):
    """Dense keys in float64 with different masks per clip: whole poses, partial poses, root-only."""
    g = torch.Generator().manual_seed(seed)
    J = model.skeleton.num_joints
    quats = matrix_to_quat(axis_angle_to_matrix(0.4 * torch.randn(B, T, J, 3, generator=g).double()))
    root = torch.cumsum(0.02 * torch.randn(B, T, 3, generator=g).double(), dim=1) + torch.tensor([0, 0.9, 0])
    rot_mask = torch.zeros(B, T, J, dtype=torch.bool)
    root_mask = torch.zeros(B, T, dtype=torch.bool)
    for b in range(B):
        if b % 3 == 0:  # whole poses
            rot_mask[b, [0, 1, 2, T - 1]], root_mask[b, [0, 1, 2, T - 1]] = True, True
        elif b % 3 == 1:  # partial poses
            rot_mask[b, ::7] = torch.rand(rot_mask[b, ::7].shape, generator=g) < 0.5
            rot_mask[b, 0, 0], root_mask[b, ::9] = True, True
        else:  # root-only keys
            rot_mask[b, ::10, 0], root_mask[b, ::10] = True, True
    return quats, root, rot_mask, root_mask


def test_key_distances_count_frames_to_the_neighbouring_keys_and_saturate():
    keys = torch.tensor([[False, True, False, False, True, False]])
    d = key_distances(keys, clip=4) * 4
    assert d[0, :, 0].tolist() == [4, 0, 1, 2, 0, 1]  # since the previous key (none before frame 1)
    assert d[0, :, 1].tolist() == [1, 0, 2, 1, 0, 4]  # until the next (none after frame 4)


def test_the_network_maps_per_frame_inputs_to_corrections_and_contact_logits():
    J, C = 21, 4
    net = TransitionModel(TINY_TRANSITION, J, C)
    d_rot, d_root, logits = net(torch.randn(2, 50, input_channels(J)))
    assert d_rot.shape == (2, 50, J, 6) and d_root.shape == (2, 50, 3) and logits.shape == (2, 50, C)
    assert d_rot.abs().max() == 0 and d_root.abs().max() == 0  # untrained: the interpolation itself
    with pytest.raises(ValueError, match="at most 128"):
        net(torch.randn(1, 129, input_channels(J)))


def test_the_default_size_trains_on_a_cpu_core():
    n = sum(p.numel() for p in TransitionModel(TransitionConfig(), 21, 4).parameters())
    assert 5e5 < n < 2e6


def test_an_untrained_model_returns_the_slerp_fill(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    net = TransitionModel(TINY_TRANSITION, model.skeleton.num_joints, len(model.profile.contact_joints))
    keys = _keys(model)
    q, p, contacts = transition_fill(model, *keys, net=net)
    fill_q, fill_p = slerp_fill_tensors(model, *keys)
    same_sign = torch.where((q * fill_q).sum(-1, keepdim=True) < 0, -q, q)
    torch.testing.assert_close(same_sign, fill_q, atol=1e-5, rtol=0)
    torch.testing.assert_close(p, fill_p, atol=1e-5, rtol=0)
    assert contacts.shape == (3, 40, len(model.profile.contact_joints))
    assert torch.equal(contacts, torch.full_like(contacts, 0.5))


def test_every_given_key_comes_back_exactly_and_the_rest_is_corrected(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    quats, root, rot_mask, root_mask = _keys(model)
    q, p, contacts = transition_fill(model, quats, root, rot_mask, root_mask, net=_net(model))
    assert q.dtype == quats.dtype and p.dtype == root.dtype
    assert torch.equal(q[rot_mask], quats[rot_mask]) and torch.equal(p[root_mask], root[root_mask])
    fill_q, fill_p = slerp_fill_tensors(model, quats, root, rot_mask, root_mask)
    assert (p - fill_p)[~root_mask].abs().max() > 1e-3  # the network moved the frames between keys
    assert ((q * fill_q).sum(-1).abs() < 1 - 1e-6)[~rot_mask].any()
    assert bool(((contacts > 0) & (contacts < 1)).all())


def test_a_batch_gives_each_clip_what_it_gives_alone_bit_for_bit(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    net = _net(model)
    keys = _keys(model)
    together = transition_fill(model, *keys, net=net)
    for b in range(3):
        alone = transition_fill(model, *(x[b : b + 1] for x in keys), net=net)
        for x, y in zip(together, alone):
            assert torch.equal(x[b : b + 1], y)


def test_a_window_longer_than_the_model_or_a_model_without_a_transition_is_refused(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    assert model.transition is None
    keys = _keys(model, B=1, T=129)
    with pytest.raises(TaskInputError, match="1 to 128"):
        transition_fill(model, *keys, net=_net(model))
    with pytest.raises(ValueError, match="no transition model"):
        transition_fill(model, *_keys(model, B=1))


def test_a_checkpoint_with_a_transition_round_trips_and_is_used_by_default(tiny_checkpoint, tmp_path):
    model = load_checkpoint(tiny_checkpoint)
    net = _net(model)
    path = save_checkpoint(tmp_path / "t.safetensors", model.metadata, model.prior, model.gmp, transition=net)
    loaded = load_checkpoint(path)
    assert loaded.metadata["transition_config"] == TINY_TRANSITION.to_dict()
    assert loaded.transition is not None and not loaded.transition.training
    for (k, a), (_, b) in zip(net.state_dict().items(), loaded.transition.state_dict().items()):
        assert torch.equal(a, b), k
    keys = _keys(model, B=1)
    for x, y in zip(transition_fill(loaded, *keys), transition_fill(model, *keys, net=net)):
        assert torch.equal(x, y)
    assert load_checkpoint(path, parts=("gmp",)).transition is not None  # it needs no other network


def test_add_transition_keeps_every_part_and_half_weights_load_as_float32(tiny_checkpoint, tmp_path):
    model = load_checkpoint(tiny_checkpoint)
    net = _net(model)
    out = add_transition(tiny_checkpoint, net, tmp_path / "h.safetensors", half=True, metrics={"val": 1.0})
    loaded = load_checkpoint(out)
    assert loaded.metadata["parts"] == ["prior", "gmp", "transition"]
    assert loaded.metadata["metrics"]["transition"] == {"val": 1.0}
    for (k, a), (_, b) in zip(model.prior.state_dict().items(), loaded.prior.state_dict().items()):
        assert torch.equal(a, b), k
    for (k, a), (_, b) in zip(net.state_dict().items(), loaded.transition.state_dict().items()):
        assert b.dtype == torch.float32 and torch.allclose(a, b, atol=1e-3, rtol=1e-3), k
    again = add_transition(out, net, tmp_path / "h2.safetensors")  # replaces the one it had
    assert load_checkpoint(again).metadata["parts"] == ["prior", "gmp", "transition"]


def test_a_bundle_takes_the_transition_of_another_file(tiny_checkpoint, tmp_path):
    model = load_checkpoint(tiny_checkpoint)
    with_t = add_transition(tiny_checkpoint, _net(model), tmp_path / "t.safetensors", metrics={"val": 2.0})
    out = bundle_checkpoints(
        tiny_checkpoint, tiny_checkpoint, tmp_path / "b.safetensors", transition_path=with_t
    )
    bundled = load_checkpoint(out)
    assert bundled.transition is not None and bundled.metadata["metrics"]["transition"] == {"val": 2.0}
    from nemf_core.errors import CheckpointError

    with pytest.raises(CheckpointError, match="no transition model"):
        bundle_checkpoints(
            tiny_checkpoint, tiny_checkpoint, tmp_path / "c.safetensors", transition_path=tiny_checkpoint
        )


def test_the_bundled_default_checkpoint_loads_its_transition_model():
    model = load_checkpoint()
    assert model.transition is not None and model.keyframe_encoder is not None
    assert model.transition.num_joints == model.skeleton.num_joints
    assert model.transition.cfg == TransitionConfig()  # the bundle's is the default size
