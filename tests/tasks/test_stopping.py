"""A task's ``should_stop`` is honoured at every stage, not only in the optimization (issue 27, item 7):
each task raises TaskStopped as soon as its stop check says so, before the stage it stopped in has run
to its end (the rendering of the next window, the next interpolation step, the next retargeting), and a
stop check that never says stop changes no result."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import nemf_core.tasks.blend as blend_module
import nemf_core.tasks.inbetween as inbetween_module
import nemf_core.tasks.reconstruct as reconstruct_module
from nemf_core.io import keyframes as kfio
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import drop_root
from nemf_core.optimization.stopping import TaskStopped, checked, stop_point
from nemf_core.rig.retarget import RigBinding
from nemf_core.tasks.blend import interpolate
from nemf_core.tasks.fit import fit_motion
from nemf_core.tasks.inbetween import inbetween
from nemf_core.tasks.reconstruct import reconstruct, window_starts
from nemf_core.tasks.sample import sample_motions
from tests.data.corpus import walker
from tests.spies import counted


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


def long_keyframes(model, fps: float = 60.0):
    """Keyframes at ``fps`` spanning two and a half clips at the model's rate (three windows or more),
    full poses every half second."""
    frames = int(2.5 * model.clip_length * fps / model.fps)
    truth = drop_root(walker(frames, seed=5, fps=fps)).to_units("m")
    keys = list(range(0, frames, int(fps / 2))) + [frames - 1]
    doc = {
        "fps": fps,
        "length": frames,
        "joints": list(truth.skeleton.names),
        "units": "m",
        "keyframes": [
            {
                "frame": f,
                "root_position": truth.root_positions[f].tolist(),
                "rotations": truth.rotations[f].tolist(),
            }
            for f in keys
        ],
    }
    return kfio.from_dict(doc, model.skeleton)


def test_stop_point_and_checked_raise_naming_the_stage():
    stop_point(None, "anything")
    stop_point(lambda: False, "anything")
    with pytest.raises(TaskStopped, match="during rendering") as raised:
        stop_point(lambda: True, "rendering")
    assert raised.value.stage == "rendering" and not isinstance(raised.value, ValueError)
    seen = []
    with pytest.raises(TaskStopped):
        for item in checked(range(5), lambda: len(seen) >= 2, "steps"):
            seen.append(item)
    assert seen == [0, 1]


def test_a_stop_during_the_rendering_of_a_long_high_rate_inbetweening_ends_it_after_one_window(
    model, monkeypatch
):
    kf = long_keyframes(model)
    windows = len(
        window_starts(round(kf.length * model.fps / kf.fps), model.clip_length, model.clip_length // 2)
    )
    assert windows >= 3
    rendered = counted(monkeypatch, inbetween_module, "decode_tensors")
    with pytest.raises(TaskStopped) as raised:
        inbetween(model, kf, iterations=2, should_stop=lambda: len(rendered) >= 1)
    assert raised.value.stage == "rendering" and len(rendered) == 1


def test_a_stop_in_the_optimization_raises_without_rendering(model, monkeypatch):
    kf = long_keyframes(model, fps=model.fps)
    rendered = counted(monkeypatch, inbetween_module, "decode_tensors")
    seen: list[int] = []
    with pytest.raises(TaskStopped) as raised:
        inbetween(
            model,
            kf,
            iterations=20,
            callback=lambda i, n, loss: seen.append(i),
            should_stop=lambda: len(seen) >= 2,
        )
    assert raised.value.stage == "optimization" and seen == [1, 2] and rendered == []


def test_a_stop_check_that_never_stops_changes_no_result(model):
    kf = long_keyframes(model)
    alone = inbetween(model, kf, iterations=2)
    checked_out = inbetween(model, kf, iterations=2, should_stop=lambda: False)
    assert np.array_equal(alone.rotations, checked_out.rotations)
    assert np.array_equal(alone.root_positions, checked_out.root_positions)


def test_a_stop_during_the_rendering_of_a_long_reconstruction_ends_it_after_one_window(model, monkeypatch):
    motion = drop_root(walker(2 * model.clip_length + 10, seed=3))
    rendered = counted(monkeypatch, reconstruct_module, "render")
    with pytest.raises(TaskStopped) as raised:
        reconstruct(model, motion, iterations=1, fps=120, should_stop=lambda: len(rendered) >= 1)
    assert raised.value.stage == "rendering" and len(rendered) == 1


def test_a_stop_during_an_interpolations_steps_ends_it_after_one_step(model, monkeypatch):
    a, b = (drop_root(walker(40, seed=s)) for s in (1, 2))
    rendered = counted(monkeypatch, blend_module, "render")
    with pytest.raises(TaskStopped) as raised:
        interpolate(model, a, b, steps=5, fps=120, should_stop=lambda: len(rendered) >= 1)
    assert raised.value.stage == "retargeting" and len(rendered) == 1


def test_a_stop_between_samples_ends_the_retargeting_after_one_motion(model, monkeypatch):
    target = walker(2, seed=0).skeleton  # the raw rig, with its static root: a binding that retargets
    retargeted = counted(monkeypatch, RigBinding, "from_model")
    with pytest.raises(TaskStopped) as raised:
        sample_motions(model, 3, seed=0, skeleton=target, should_stop=lambda: len(retargeted) >= 1)
    assert raised.value.stage == "retargeting" and len(retargeted) == 1


def test_a_fit_stopped_in_its_optimization_raises_instead_of_rendering():
    seen: list[int] = []
    with pytest.raises(TaskStopped) as raised:
        fit_motion(
            drop_root(walker(20, seed=0)),
            iterations=50,
            callback=lambda i, n, loss: seen.append(i),
            should_stop=lambda: len(seen) >= 3,
        )
    assert raised.value.stage == "optimization" and seen == [1, 2, 3]


def test_a_batch_of_clips_stops_between_its_clips_with_the_latents_before_that_iteration(model, monkeypatch):
    """Three clips in lockstep: a stop that comes after the first clip of iteration 2 is scored ends the
    optimization before the second (not at the start of iteration 3), with the latents of iteration 1."""
    import nemf_core.optimization.engine as engine
    from nemf_core.model.decoding import decode_tensors
    from nemf_core.optimization import Targets, TTOConfig, optimize_latents
    from nemf_core.tasks.sample import sample_latents

    z_l, z_g = sample_latents(model, 3, seed=1)
    with torch.no_grad():
        targets = Targets.full(*decode_tensors(model, z_l, z_g))
    start = sample_latents(model, 3, seed=2)
    once = optimize_latents(model, targets, *start, TTOConfig(iterations=1))
    scored = counted(monkeypatch, engine, "energy_inputs")
    res = optimize_latents(
        model, targets, *start, TTOConfig(iterations=50), should_stop=lambda: len(scored) >= 4
    )
    assert res.cancelled and res.iterations == 1 and len(scored) == 4
    assert torch.equal(res.z_local, once.z_local) and torch.equal(res.z_global, once.z_global)


def tracked(monkeypatch, owner, name: str) -> tuple[list[int], list[int]]:
    """Replace ``owner.name`` by a wrapper that records each call's start and each return (two lists)."""
    started: list[int] = []
    finished: list[int] = []
    real = getattr(owner, name)

    def wrapper(*args, **kwargs):
        started.append(1)
        out = real(*args, **kwargs)
        finished.append(1)
        return out

    monkeypatch.setattr(owner, name, wrapper)
    return started, finished


def trips_inside(started: list[int], calls: int = 3):
    """A stop check that says stop at its ``calls``-th call once ``started`` is not empty."""
    seen: list[int] = []

    def should_stop() -> bool:
        if started:
            seen.append(1)
        return len(seen) >= calls

    return should_stop


def test_a_stop_while_a_sample_is_retargeted_ends_it_between_the_rigs_joints(model, monkeypatch):
    target = walker(2, seed=0).skeleton  # the raw rig: its static root above the model's joints
    started, finished = tracked(monkeypatch, RigBinding, "from_model")
    with pytest.raises(TaskStopped, match="retargeting"):
        sample_motions(model, 1, seed=0, skeleton=target, should_stop=trips_inside(started))
    assert started == [1] and finished == []


def test_a_stop_while_keys_are_restored_on_the_users_rig_ends_it_between_joints(model, monkeypatch):
    raw = walker(60, seed=4)  # on the raw rig, with its static root and animated hips
    doc = {
        "fps": 30,
        "length": 60,
        "joints": list(raw.skeleton.names),
        "units": raw.skeleton.units,
        "skeleton": raw.skeleton.to_dict(),
        "keyframes": [
            {"frame": f, "root_position": [0.0, 90.0, 4.0 * f], "rotations": raw.rotations[f].tolist()}
            for f in (0, 30, 59)
        ],
    }
    kf = kfio.from_dict(doc, None)
    started, finished = tracked(monkeypatch, RigBinding, "restore_keys")
    with pytest.raises(TaskStopped, match="retargeting"):
        inbetween(model, kf, iterations=1, should_stop=trips_inside(started))
    assert started == [1] and finished == []
