import numpy as np
import pytest
import torch

from nemf_core.errors import MotionFormatError, UnitsError
from nemf_core.io import keyframes as kfio
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.fill import fill_quats
from nemf_core.motion.ops import drop_root
from nemf_core.rotations import quat_conjugate, quat_multiply
from nemf_core.tasks.inbetween import inbetween, slerp_fill
from tests.data.corpus import walker


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


def keyframe_doc(motion, frames, partial=None):
    """A keyframe document from a metre-unit motion on the model skeleton at ``frames``."""
    doc = {
        "fps": 30,
        "length": motion.num_frames,
        "joints": list(motion.skeleton.names),
        "units": "m",
        "rotation_format": "quat_wxyz",
        "keyframes": [],
    }
    for f in frames:
        kf = {
            "frame": int(f),
            "root_position": motion.root_positions[f].tolist(),
            "rotations": motion.rotations[f].tolist(),
        }
        if partial is not None and f in partial:
            kf["rotations"] = {n: motion.rotations[f, motion.skeleton.index(n)].tolist() for n in partial[f]}
        doc["keyframes"].append(kf)
    return doc


def angle(q1, q2):
    d = quat_multiply(torch.from_numpy(q1), quat_conjugate(torch.from_numpy(q2)))
    return float(2 * torch.acos(d[..., 0].abs().clamp(max=1)).max())


@pytest.fixture(scope="module")
def truth(model):
    return drop_root(walker(60, seed=11)).to_units("m")


def test_keyframes_come_back_exactly(model, truth):
    frames = [0, 20, 40, 59]
    kf = kfio.from_dict(keyframe_doc(truth, frames), model.skeleton)
    out = inbetween(model, kf, iterations=10)
    assert out.num_frames == 60 and out.skeleton.units == "m"
    for f in frames:
        assert angle(out.rotations[f], truth.rotations[f]) < 1e-5
        np.testing.assert_allclose(out.root_positions[f], truth.root_positions[f], atol=1e-6)


def test_the_keyframe_correction_does_not_pop(model, truth):
    kf = kfio.from_dict(keyframe_doc(truth, [0, 30, 59]), model.skeleton)
    out = inbetween(model, kf, iterations=5)
    step = np.linalg.norm(np.diff(out.root_positions, axis=0), axis=-1)
    assert step.max() < 4 * np.median(step) + 1e-3  # no frame jumps far more than its neighbours


def test_partial_keyframes_constrain_only_the_given_joints(model, truth):
    partial = {30: ["Hips", "UpperLeg_L"]}
    kf = kfio.from_dict(keyframe_doc(truth, [0, 30, 59], partial), model.skeleton)
    assert kf.rotation_mask[1].sum() == 2
    out = inbetween(model, kf, iterations=3)
    j = model.skeleton.index("UpperLeg_L")
    assert angle(out.rotations[30, j], truth.rotations[30, j]) < 1e-5


def test_root_only_keyframes_are_accepted(model, truth):
    doc = keyframe_doc(truth, [0, 59])
    for k in doc["keyframes"]:
        del k["rotations"]
    out = inbetween(model, kfio.from_dict(doc, model.skeleton), iterations=2)
    np.testing.assert_allclose(out.root_positions[59], truth.root_positions[59], atol=1e-6)


def test_slerp_fill_interpolates_between_keyframes(model, truth):
    kf = kfio.from_dict(keyframe_doc(truth, [0, 40]), model.skeleton)
    fill = slerp_fill(model, kf)
    np.testing.assert_allclose(
        fill.root_positions[20], (truth.root_positions[0] + truth.root_positions[40]) / 2, atol=1e-9
    )
    keys = torch.zeros(1, 12, 1, 4, dtype=torch.float64)
    keys[0, 0, 0] = torch.tensor([1.0, 0, 0, 0])
    keys[0, 10, 0] = torch.tensor([0.0, 1, 0, 0])
    mask = torch.zeros(1, 12, 1, dtype=torch.bool)
    mask[0, [0, 10]] = True
    q = fill_quats(keys, mask)[0, :, 0].numpy()
    np.testing.assert_allclose(q[5], [np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0], atol=1e-9)
    np.testing.assert_allclose(q[11], [0, 1, 0, 0], atol=1e-12)  # held after the last keyframe


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda d: d["keyframes"].reverse(), "keyframes[1].frame"),
        (lambda d: d["keyframes"].append(dict(d["keyframes"][-1])), "keyframes[2].frame"),
        (lambda d: d["keyframes"][0].update(frame=-1), "keyframes[0].frame"),
        (lambda d: d["keyframes"][1].update(frame=10**9), "keyframes[1].frame"),
        (lambda d: d.update(joints=d["joints"][:-1] + ["Tail"]), "joints"),
        (
            lambda d: (
                d["keyframes"][0]["rotations"][3].__setitem__(0, 0.0)
                or d["keyframes"][0]["rotations"].__setitem__(3, [0, 0, 0, 0])
            ),
            "keyframes[0].rotations[3]",
        ),
        (lambda d: d["keyframes"][0].update(rotations={"Tail": [1, 0, 0, 0]}), "keyframes[0].rotations"),
        (lambda d: d.update(length=500), "length"),
        (lambda d: d.update(keyframes=[]), "keyframes"),
        (
            lambda d: d["keyframes"][0].update(root_position=[0, float("nan"), 0]),
            "keyframes[0].root_position[1]",
        ),
    ],
)
def test_bad_keyframe_documents_name_the_field(model, truth, change, field):
    doc = keyframe_doc(truth, [0, 59])
    change(doc)
    with pytest.raises(MotionFormatError) as info:
        kfio.from_dict(doc, model.skeleton, max_length=128)
    assert info.value.field == field


def test_inbetween_command_writes_the_motion(tiny_checkpoint, model, truth, tmp_path):
    import json

    from typer.testing import CliRunner

    from nemf_apps.cli import app
    from nemf_core.io import bvh

    src = tmp_path / "keys.json"
    src.write_text(json.dumps(keyframe_doc(truth, [0, 30, 59])))
    result = CliRunner().invoke(
        app,
        [
            "inbetween",
            str(src),
            str(tmp_path / "out.bvh"),
            "--iterations",
            "2",
            "--checkpoint",
            str(tiny_checkpoint),
        ],
    )
    assert result.exit_code == 0, result.output
    out = bvh.load(tmp_path / "out.bvh", units="cm").to_units("m")
    np.testing.assert_allclose(out.root_positions[30], truth.root_positions[30], atol=1e-5)
    bad = tmp_path / "bad.json"
    bad.write_text('{"fps": 30, "length": 10, "keyframes": [{"frame": 12, "root_position": [0, 1, 0]}]}')
    result = CliRunner().invoke(
        app, ["inbetween", str(bad), str(tmp_path / "x.bvh"), "--checkpoint", str(tiny_checkpoint)]
    )
    assert result.exit_code == 2 and "keyframes[0].frame" in result.output


def test_a_batch_gives_each_set_what_it_gives_alone(model, truth):
    """Two keyframe sets of one length (one partial, one in centimetres) optimized together: each
    result is bit for bit the set's own in-betweening; sets of different lengths are refused by name."""
    from nemf_core.errors import TaskInputError
    from nemf_core.tasks.inbetween import inbetween_batch

    a = kfio.from_dict(keyframe_doc(truth, [0, 20, 59]), model.skeleton)
    doc_b = keyframe_doc(truth, [0, 35, 59], partial={35: ["Hips", "Spine"]})
    doc_b["units"] = "cm"
    for k in doc_b["keyframes"]:
        k["root_position"] = [100 * x for x in k["root_position"]]
    b = kfio.from_dict(doc_b, model.skeleton)
    together = inbetween_batch(model, [a, b], iterations=8)
    for kf, out in zip((a, b), together):
        alone = inbetween(model, kf, iterations=8)
        assert out.skeleton.units == alone.skeleton.units == kf.units
        np.testing.assert_array_equal(out.root_positions, alone.root_positions)
        np.testing.assert_array_equal(out.rotations, alone.rotations)
    doc_c = keyframe_doc(truth, [0, 59])
    doc_c["length"] = 70
    with pytest.raises(TaskInputError, match="one length"):
        inbetween_batch(model, [a, kfio.from_dict(doc_c, model.skeleton)], iterations=1)


def test_the_configs_iteration_count_is_the_one_that_runs(model, truth):
    """``config=TTOConfig(iterations=50)`` runs 50 iterations (an ``iterations`` default overrode it)."""
    from nemf_core.optimization import TTOConfig

    kf = kfio.from_dict(keyframe_doc(truth, [0, 59]), model.skeleton)
    calls = []
    inbetween(model, kf, config=TTOConfig(iterations=50), callback=lambda i, n, loss: calls.append((i, n)))
    assert calls == [(i, 50) for i in range(1, 51)]


def test_an_iteration_count_that_conflicts_with_the_config_is_refused(model, truth):
    from nemf_core.optimization import TTOConfig

    kf = kfio.from_dict(keyframe_doc(truth, [0, 59]), model.skeleton)
    with pytest.raises(ValueError, match="iterations=3 conflicts with config.iterations=5"):
        inbetween(model, kf, iterations=3, config=TTOConfig(iterations=5))


def test_keyframes_in_centimetres_declared_as_metres_are_refused_with_a_hint(model, truth):
    doc = keyframe_doc(truth, [0, 30, 59])
    for key in doc["keyframes"]:
        key["root_position"] = [100 * x for x in key["root_position"]]  # centimetres, still "m"
    kf = kfio.from_dict(doc, model.skeleton)
    with pytest.raises(UnitsError) as err:
        inbetween(model, kf, iterations=0)
    assert err.value.field == "keyframes[0].root_position"
    assert (
        'm from the floor at frame 0, over the limit of 10 m; are the lengths in "cm" rather than "m"?'
        in str(err.value)
    )


@pytest.mark.slow
def test_a_batch_on_the_bundled_model_gives_each_set_its_result_alone_at_the_default_iterations():
    """Four different keyframe sets of 41 frames (poses of sampled motions) in-betweened together for
    the default 600 iterations on the bundled model: each result is, to the bit, the set's in-betweening
    alone (on any CPU: the clips run in lockstep, each by the calls it gets alone). (Before the batch summed the clips'
    energies and encoded and decoded each clip as alone, these sets came out up to 0.60 cm and 2.7
    degrees from their results alone after 60 iterations, 0.72 cm and 3.3 degrees after 600.)"""
    from nemf_core.optimization.iterations import DEFAULT_ITERATIONS
    from nemf_core.tasks.inbetween import inbetween_batch
    from nemf_core.tasks.sample import sample_motions

    model = load_checkpoint()
    frame_sets = [(0, 20, 40), (0, 40), (0, 8, 16, 30, 40), (0, 12, 25, 40)]
    motions = sample_motions(model, 4, seed=5)
    sets = [
        kfio.from_dict(keyframe_doc(m.frames(0, 41), frames), model.skeleton)
        for m, frames in zip(motions, frame_sets)
    ]
    together = inbetween_batch(model, sets)
    for kf, out in zip(sets, together):
        alone = inbetween(model, kf)
        assert alone.num_frames == 41 and DEFAULT_ITERATIONS == 600
        np.testing.assert_array_equal(out.root_positions, alone.root_positions)  # to the bit
        np.testing.assert_array_equal(out.rotations, alone.rotations)


@pytest.fixture(scope="module")
def encoder_model(tiny_checkpoint, tmp_path_factory):
    """The tiny model with a keyframe encoder (warm-started, then nudged so that it reads the masks) and
    7 in-betweening iterations recorded for it; and the unnudged warm start."""
    from nemf_core.model.checkpoint import save_checkpoint
    from nemf_core.model.keyframe_encoder import KeyframeEncoder

    base = load_checkpoint(tiny_checkpoint)
    warm = KeyframeEncoder.from_prior(base.prior, base.skeleton.parents)
    nudged = KeyframeEncoder.from_prior(base.prior, base.skeleton.parents)
    g = torch.Generator().manual_seed(5)
    with torch.no_grad():
        for p in nudged.parameters():
            p.add_(0.02 * torch.randn(p.shape, generator=g))
    meta = {**base.metadata, "inbetween": {"iterations": 7}}
    folder = tmp_path_factory.mktemp("encoder_model")
    paths = [
        save_checkpoint(folder / f"{name}.safetensors", meta, base.prior, base.gmp, enc)
        for name, enc in (("nudged", nudged), ("warm", warm))
    ]
    return tuple(load_checkpoint(p) for p in paths)


def test_a_warm_started_encoder_starts_where_the_slerp_encoding_does(model, encoder_model, truth):
    kf = kfio.from_dict(keyframe_doc(truth, [0, 20, 59]), model.skeleton)
    warm = encoder_model[1]
    a = inbetween(warm, kf, iterations=0, start="encoder")
    b = inbetween(warm, kf, iterations=0, start="slerp")
    np.testing.assert_allclose(a.rotations, b.rotations, atol=1e-4)
    np.testing.assert_allclose(a.root_positions, b.root_positions, atol=1e-4)


def test_with_a_keyframe_encoder_keys_stay_exact_batches_match_and_its_iteration_count_is_the_default(
    encoder_model, truth
):
    from nemf_core.tasks.inbetween import default_iterations, inbetween_batch

    enc_model = encoder_model[0]
    assert default_iterations(enc_model) == 7
    frames = [0, 9, 30, 59]
    a = kfio.from_dict(keyframe_doc(truth, frames), enc_model.skeleton)
    b = kfio.from_dict(keyframe_doc(truth, [0, 40, 59], partial={40: ["Hips", "Spine"]}), enc_model.skeleton)
    calls = []
    out = inbetween(enc_model, a, callback=lambda i, n, loss: calls.append((i, n)))
    assert calls == [(i, 7) for i in range(1, 8)]
    for f in frames:
        assert angle(out.rotations[f], truth.rotations[f]) < 1e-5
        np.testing.assert_allclose(out.root_positions[f], truth.root_positions[f], atol=1e-6)
    slerp = inbetween(enc_model, a, start="slerp")
    assert np.abs(slerp.rotations - out.rotations).max() > 1e-4  # the encoder's start differs
    together = inbetween_batch(enc_model, [a, b])
    for kf, got in zip((a, b), together):
        alone = inbetween(enc_model, kf)
        np.testing.assert_array_equal(got.rotations, alone.rotations)
        np.testing.assert_array_equal(got.root_positions, alone.root_positions)


def test_the_encoder_start_needs_an_encoder_and_unknown_starts_are_refused(model, truth):
    from nemf_core.errors import TaskInputError
    from nemf_core.tasks.inbetween import default_iterations

    kf = kfio.from_dict(keyframe_doc(truth, [0, 59]), model.skeleton)
    with pytest.raises(TaskInputError, match="no keyframe encoder"):
        inbetween(model, kf, iterations=1, start="encoder")
    with pytest.raises(TaskInputError, match="start must be one of"):
        inbetween(model, kf, iterations=1, start="learned")
    from nemf_core.optimization import DEFAULT_ITERATIONS

    assert default_iterations(model) == DEFAULT_ITERATIONS


def _steps(q: np.ndarray) -> np.ndarray:
    """(T-1,) largest rotation (rad) of any joint from each frame to the next, of (T, J, 4) quats."""
    d = quat_multiply(torch.from_numpy(q[1:]), quat_conjugate(torch.from_numpy(q[:-1])))
    return (2 * torch.acos(d[..., 0].abs().clamp(max=1))).amax(-1).numpy()


def test_keyframes_longer_than_a_clip_are_in_betweened_in_windows_without_a_seam(model):
    from nemf_core.tasks.inbetween import inbetween_batch, inbetween_tensors, keyframe_tensors
    from nemf_core.tasks.reconstruct import window_starts

    L = model.clip_length
    T = 2 * L + 37
    long_truth = drop_root(walker(T, seed=4)).to_units("m")
    frames = [*range(0, T, 12), T - 1]
    kf = kfio.from_dict(keyframe_doc(long_truth, frames), model.skeleton)
    out = inbetween(model, kf, iterations=6)
    assert out.num_frames == T
    for f in frames:
        assert angle(out.rotations[f], long_truth.rotations[f]) < 1e-5
        np.testing.assert_allclose(out.root_positions[f], long_truth.root_positions[f], atol=1e-6)
    # no seam: no step of the blended result is larger than the windows' own steps allow
    q, r, rm, pm = keyframe_tensors(kf)
    starts = window_starts(T, L, L // 2)
    own = max(
        _steps(
            inbetween_tensors(
                model, q[:, s : s + L], r[:, s : s + L], rm[:, s : s + L], pm[:, s : s + L], iterations_cfg(6)
            )[0][0].numpy()
        ).max()
        for s in starts
    )
    assert _steps(out.rotations).max() <= 1.5 * own + 0.01
    # a batch of two long sets gives each what it gives alone
    other = kfio.from_dict(keyframe_doc(long_truth, [0, 50, 170, T - 1]), model.skeleton)
    together = inbetween_batch(model, [kf, other], iterations=6)
    np.testing.assert_array_equal(together[0].rotations, out.rotations)
    np.testing.assert_array_equal(
        together[1].root_positions, inbetween(model, other, iterations=6).root_positions
    )


def iterations_cfg(n):
    from nemf_core.optimization import TTOConfig

    return TTOConfig(iterations=n)


def test_the_foot_lock_keeps_every_key_and_changes_only_leg_rotations(model, truth):
    frames = [0, 20, 40, 59]
    kf = kfio.from_dict(keyframe_doc(truth, frames, partial={20: ["Hips", "UpperLeg_L"]}), model.skeleton)
    free = inbetween(model, kf, iterations=5)
    locked = inbetween(model, kf, iterations=5, foot_lock=True)
    np.testing.assert_array_equal(locked.root_positions, free.root_positions)
    for f in frames:
        given = kf.rotation_mask[kf.frames.tolist().index(f)]
        np.testing.assert_array_equal(locked.rotations[f][given], free.rotations[f][given])
    legs = {
        model.skeleton.index(n)
        for n in ("UpperLeg_L", "LowerLeg_L", "Foot_L", "UpperLeg_R", "LowerLeg_R", "Foot_R")
    }
    others = [j for j in range(model.skeleton.num_joints) if j not in legs]
    np.testing.assert_array_equal(locked.rotations[:, others], free.rotations[:, others])


def test_a_contact_weight_changes_the_result_and_none_keeps_the_models(model, truth):
    kf = kfio.from_dict(keyframe_doc(truth, [0, 20, 59]), model.skeleton)
    plain = inbetween(model, kf, iterations=4)
    assert np.array_equal(inbetween(model, kf, iterations=4, contact_weight=None).rotations, plain.rotations)
    assert not np.array_equal(
        inbetween(model, kf, iterations=4, contact_weight=5.0).rotations, plain.rotations
    )


@pytest.fixture(scope="module")
def transition_model(tiny_checkpoint, tmp_path_factory):
    """The tiny model with a (randomly initialized, output-scaled) tiny transition model."""
    from nemf_core.model.checkpoint import add_transition
    from nemf_core.model.transition import TINY_TRANSITION, TransitionModel

    base = load_checkpoint(tiny_checkpoint)
    torch.manual_seed(0)
    net = TransitionModel(TINY_TRANSITION, base.skeleton.num_joints, len(base.profile.contact_joints))
    with torch.no_grad():  # an untrained model returns the fill exactly: make it correct something
        net.head.weight.normal_(0.0, 0.05)
        net.head.bias.normal_(0.0, 0.05)
    path = add_transition(tiny_checkpoint, net, tmp_path_factory.mktemp("transition") / "t.safetensors")
    return load_checkpoint(path)


def test_each_method_keeps_the_keys_and_a_batch_gives_each_set_its_result_alone(transition_model, truth):
    """nemf, transition and transition+nemf: keys exact, each set of a batch as alone, and the methods
    differ from each other (the transition model's result is not the fill, and the optimization moves it)."""
    from nemf_core.tasks.inbetween import inbetween_batch

    sets = [
        kfio.from_dict(keyframe_doc(truth, frames), transition_model.skeleton)
        for frames in ((0, 12, 29), (0, 29), (0, 5, 20, 29))
    ]
    results = {}
    for method in ("nemf", "transition", "transition+nemf"):
        together = inbetween_batch(transition_model, sets, iterations=4, method=method)
        for kf, out in zip(sets, together):
            alone = inbetween(transition_model, kf, iterations=4, method=method)
            np.testing.assert_array_equal(out.rotations, alone.rotations)
            np.testing.assert_array_equal(out.root_positions, alone.root_positions)
            for f in kf.frames:
                np.testing.assert_allclose(out.root_positions[f], truth.root_positions[f], atol=1e-9)
        results[method] = together[0]
    fill = slerp_fill(transition_model, sets[0])
    assert not np.allclose(results["transition"].rotations, fill.rotations, atol=1e-4)
    assert not np.allclose(results["transition+nemf"].rotations, results["transition"].rotations, atol=1e-4)
    assert not np.allclose(results["transition+nemf"].rotations, results["nemf"].rotations, atol=1e-4)


def test_the_transition_methods_are_refused_where_they_cannot_run(model, transition_model, truth):
    from nemf_core.errors import TaskInputError

    kf = kfio.from_dict(keyframe_doc(truth, (0, 29)), model.skeleton)
    with pytest.raises(TaskInputError, match="no transition model"):
        inbetween(model, kf, iterations=1, method="transition")
    with pytest.raises(TaskInputError, match="method must be one of"):
        inbetween(transition_model, kf, iterations=1, method="sparkle")
    doc = keyframe_doc(truth, (0, 29))
    doc["fps"] = 60
    with pytest.raises(TaskInputError, match="at the model's 30 fps"):
        inbetween(transition_model, kfio.from_dict(doc, model.skeleton), iterations=1, method="transition")


def test_the_transition_methods_foot_lock_follows_the_transition_models_contacts(
    transition_model, truth, monkeypatch
):
    """With method='transition' the foot lock pins the feet where the transition model says they are
    planted, not where the GMP does: contacts the lock receives are the transition model's."""
    from nemf_core.model import transition as transition_module
    from nemf_core.tasks import foot_lock as foot_lock_module

    kf = kfio.from_dict(keyframe_doc(truth, (0, 12, 29)), transition_model.skeleton)
    seen = []
    real = foot_lock_module.foot_lock

    def spy(motion, profile, contacts=None, **kw):
        seen.append(np.array(contacts))
        return real(motion, profile, contacts=contacts, **kw)

    monkeypatch.setattr(foot_lock_module, "foot_lock", spy)
    probs = []
    real_fill = transition_module.transition_fill

    def fill_spy(*args, **kw):
        out = real_fill(*args, **kw)
        probs.append(out[2])
        return out

    monkeypatch.setattr(transition_module, "transition_fill", fill_spy)
    locked = inbetween(transition_model, kf, method="transition", foot_lock=True)
    assert len(seen) == 1 and len(probs) == 1
    np.testing.assert_allclose(seen[0], probs[0][0].double().numpy())
    free = inbetween(transition_model, kf, method="transition")
    for f in kf.frames:  # keys still exact
        np.testing.assert_allclose(locked.root_positions[f], truth.root_positions[f], atol=1e-9)
    assert locked.num_frames == free.num_frames


def test_auto_runs_the_checkpoints_chosen_method_where_it_can_and_nemf_elsewhere(
    model, transition_model, truth, monkeypatch
):
    from nemf_core.tasks.inbetween import auto_method

    kf = kfio.from_dict(keyframe_doc(truth, (0, 12, 29)), transition_model.skeleton)
    # no choice recorded, or no transition model: nemf
    assert auto_method(transition_model, 30, 30.0) == "nemf" and auto_method(model, 30, 30.0) == "nemf"
    np.testing.assert_array_equal(
        inbetween(model, kf, iterations=2).rotations,
        inbetween(model, kf, iterations=2, method="nemf").rotations,
    )
    monkeypatch.setitem(transition_model.metadata, "inbetween", {"method": "transition"})
    assert auto_method(transition_model, 30, 30.0) == "transition"
    assert auto_method(transition_model, transition_model.clip_length + 1, 30.0) == "nemf"  # long: windows
    assert auto_method(transition_model, 30, 60.0) == "nemf"  # another rate
    auto = inbetween(transition_model, kf, iterations=2)
    np.testing.assert_array_equal(
        auto.rotations, inbetween(transition_model, kf, method="transition").rotations
    )
    doc = keyframe_doc(truth, (0, 29))
    doc["fps"] = 60  # the transition model cannot take it: auto falls back to the optimization
    at_60 = kfio.from_dict(doc, transition_model.skeleton)
    np.testing.assert_array_equal(
        inbetween(transition_model, at_60, iterations=2).rotations,
        inbetween(transition_model, at_60, iterations=2, method="nemf").rotations,
    )
