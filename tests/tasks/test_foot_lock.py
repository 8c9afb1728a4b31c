"""The foot lock pins a planted foot that slides, keeps the foot's world orientation, leaves given
keyframe values, the root and far frames bit-identical, works in any units and never gives NaN."""

import numpy as np
import pytest
import torch

from nemf_apps.bench.metrics import foot_skating
from nemf_core.features.representation import foot_contacts, local_rotations_from_global
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.kinematics import forward_kinematics, motion_global_positions
from nemf_core.motion.motion import Motion
from nemf_core.rotations import axis_angle_to_matrix, geodesic_distance, matrix_to_quat, quat_to_matrix
from nemf_core.tasks.foot_lock import REACH_EPSILON, find_legs, foot_lock

FPS = 30.0
FRAMES = 60
RUN = slice(10, 31)  # the left foot's planted frames, 10 to 30
BLEND = 4


@pytest.fixture(scope="module")
def model():
    return load_checkpoint()  # the bundled skeleton (bones along local x, Y up, metres) and profile


def rot(axis: str, angle) -> np.ndarray:
    """Rotations (..., 3, 3) by ``angle`` (...,) radians about the world axis ``axis``."""
    v = np.zeros(np.shape(angle) + (3,))
    v[..., "xyz".index(axis)] = angle
    return axis_angle_to_matrix(torch.as_tensor(v)).numpy()


def walk(skeleton, stride: float = 0.15, bend: float = 0.5, lift: float = 0.0) -> Motion:
    """A 2 s gait cycle facing +Z: each thigh swings sinusoidally (the left one's stance centred on
    frame 20, the right one's a second later), knees bent by ``bend`` rad in stance and more in the
    swing, feet flat, the root moving forward at the speed that nearly cancels the stance swing (the
    planted ankle still slides by about 5 cm over frames 10-30) and rising by ``lift`` m mid-stance."""
    t = np.arange(FRAMES) / FPS
    omega = np.pi
    J = skeleton.num_joints
    G = np.broadcast_to(np.eye(3), (FRAMES, J, 3, 3)).copy()
    G[:, :13] = rot("z", np.pi / 2)  # pelvis, spine and arms: the bones' local x points up
    for side, sign, centre in (("L", 1.0, 20 / FPS), ("R", -1.0, 20 / FPS + 1.0)):
        hip, knee, ankle, toe = (
            skeleton.index(f"{n}_{side}") for n in ("UpperLeg", "LowerLeg", "Foot", "Toes")
        )
        l1, l2 = abs(skeleton.offsets[knee, 0]), abs(skeleton.offsets[ankle, 0])
        phase = omega * (t - centre)
        b = bend + 0.6 * np.clip(-np.cos(phase), 0, None)
        reach = np.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(b))  # hip to ankle
        swing = np.arcsin(l2 * np.sin(b) / reach) + np.arcsin(-stride * np.sin(phase) / reach)
        down = rot("z", -sign * np.pi / 2)  # the leg's bones point down
        G[:, hip] = rot("x", -swing) @ down
        G[:, knee] = rot("x", b - swing) @ down
        G[:, ankle] = G[:, toe] = rot("y", -sign * np.pi / 2)  # toes forward
    L = local_rotations_from_global(torch.as_tensor(G), skeleton.parents)
    height = 0.87 + lift * np.exp(-(((t - 20 / FPS) / 0.1) ** 2))
    root = np.stack([np.zeros(FRAMES), height, stride * omega * t], axis=1)
    return Motion(skeleton, matrix_to_quat(L).numpy(), root, FPS)


def left_contacts() -> np.ndarray:
    c = np.zeros((FRAMES, 4), dtype=bool)  # Foot_L, Toes_L, Foot_R, Toes_R
    c[RUN, 0] = True
    return c


def world(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (T, J, 3, 3) and positions (T, J, 3) in the motion's units."""
    G, P = forward_kinematics(
        quat_to_matrix(torch.as_tensor(motion.rotations)),
        torch.as_tensor(motion.root_positions),
        torch.as_tensor(motion.skeleton.offsets),
        motion.skeleton.parents,
    )
    return G.numpy(), P.numpy()


def changed_frames(a: Motion, b: Motion) -> np.ndarray:
    return np.flatnonzero((a.rotations != b.rotations).any(axis=(1, 2)))


def test_the_legs_are_found_from_the_profile(model):
    sk = model.skeleton
    left, right = find_legs(sk, model.profile)
    assert (left.pelvis, left.hip, left.knee, left.ankle) == tuple(
        sk.index(n) for n in ("Hips", "UpperLeg_L", "LowerLeg_L", "Foot_L")
    )
    assert left.contact_columns == (0, 1) and right.contact_columns == (2, 3)


def test_a_sliding_planted_foot_is_pinned(model):
    motion = walk(model.skeleton)
    ankle = model.skeleton.index("Foot_L")
    before = motion_global_positions(motion)[RUN, ankle][:, [0, 2]]
    assert np.ptp(before, axis=0).max() > 0.04  # the synthetic slide: about 5 cm

    locked = foot_lock(motion, model.profile, contacts=left_contacts(), blend_frames=BLEND)
    after = motion_global_positions(locked)
    assert np.ptp(after[RUN, ankle][:, [0, 2]], axis=0).max() < 0.005
    assert np.allclose(after[RUN, ankle], motion_global_positions(motion)[RUN, ankle].mean(axis=0), atol=1e-9)

    steps = torch.zeros(1, FRAMES - 1, dtype=torch.bool)
    steps[0, 10:30] = True
    skate = [
        foot_skating(torch.as_tensor(motion_global_positions(m))[None], [ankle], [0.08], "y", steps).item()
        for m in (motion, locked)
    ]
    assert skate[0] > 0.1 and skate[1] < 1e-6  # cm per frame on the planted steps
    right = [model.skeleton.index(n) for n in ("UpperLeg_R", "LowerLeg_R", "Foot_R")]
    assert np.array_equal(locked.rotations[:, right], motion.rotations[:, right])  # no contact there


def test_the_foot_keeps_its_world_rotation(model):
    motion = walk(model.skeleton)
    locked = foot_lock(motion, model.profile, contacts=left_contacts(), blend_frames=BLEND)
    (G0, _), (G1, _) = world(motion), world(locked)
    for name in ("Foot_L", "Toes_L"):
        j = model.skeleton.index(name)
        angle = geodesic_distance(torch.as_tensor(G0[:, j]), torch.as_tensor(G1[:, j]), eps=0.0)
        assert angle.max().item() < 1e-6
    hip = model.skeleton.index("UpperLeg_L")
    moved = geodesic_distance(torch.as_tensor(G0[RUN, hip]), torch.as_tensor(G1[RUN, hip]), eps=0.0)
    assert moved.max().item() > 1e-2  # the leg did turn


def test_kept_values_and_the_root_come_back_exactly(model):
    sk = model.skeleton
    motion = walk(sk)
    rng = np.random.default_rng(0)
    keep = rng.random((FRAMES, sk.num_joints)) < 0.1
    keep[:, [sk.index("UpperLeg_L"), sk.index("LowerLeg_L"), sk.index("Foot_L")]] = False
    keep[20, sk.index("LowerLeg_L")] = True  # a knee keyframe mid-run
    keep[27, sk.index("Foot_L")] = True  # an ankle keyframe
    locked = foot_lock(motion, model.profile, contacts=left_contacts(), keep=keep, blend_frames=BLEND)

    assert np.array_equal(locked.rotations[keep], motion.rotations[keep])
    assert np.array_equal(locked.root_positions, motion.root_positions)
    chain = [sk.index(n) for n in ("UpperLeg_L", "LowerLeg_L", "Foot_L")]
    assert np.array_equal(locked.rotations[[20, 27]][:, chain], motion.rotations[[20, 27]][:, chain])

    ankle = sk.index("Foot_L")
    after = motion_global_positions(locked)[:, ankle]
    assert np.ptp(after[10:16, [0, 2]], axis=0).max() < 1e-6  # pinned away from the keys' fades
    free = foot_lock(motion, model.profile, contacts=left_contacts(), blend_frames=BLEND)
    assert np.array_equal(locked.rotations[:16], free.rotations[:16])


def test_corrections_fade_in_and_out_and_far_frames_are_untouched(model):
    motion = walk(model.skeleton)
    locked = foot_lock(motion, model.profile, contacts=left_contacts(), blend_frames=BLEND)
    assert changed_frames(motion, locked).tolist() == list(range(10 - BLEND, 31 + BLEND))

    hard = foot_lock(motion, model.profile, contacts=left_contacts(), blend_frames=0)
    assert changed_frames(motion, hard).tolist() == list(range(10, 31))

    def correction(m: Motion) -> np.ndarray:
        """(T, 3) angle (rad) between the locked and given local rotations of hip, knee and ankle."""
        chain = [model.skeleton.index(n) for n in ("UpperLeg_L", "LowerLeg_L", "Foot_L")]
        dot = np.abs((m.rotations[:, chain] * motion.rotations[:, chain]).sum(-1))
        return 2 * np.arccos(np.clip(dot, 0.0, 1.0))

    smooth, sudden = np.diff(correction(locked), axis=0), np.diff(correction(hard), axis=0)
    assert np.abs(smooth).max() < 0.5 * np.abs(sudden).max()  # no pop: the blend spreads the jump
    ramp_in = correction(locked)[10 - BLEND - 1 : 11, 0]
    assert (np.diff(ramp_in) > 0).all() and ramp_in[0] < 1e-6  # smoothstep from zero to the run's value


def test_centimetres_give_the_same_lock_scaled(model):
    motion = walk(model.skeleton)
    in_m = foot_lock(motion, model.profile, contacts=left_contacts())
    cm = motion.to_units("cm")
    in_cm = foot_lock(cm, model.profile, contacts=left_contacts())
    assert in_cm.skeleton.units == "cm"
    assert np.array_equal(in_cm.root_positions, cm.root_positions)
    assert np.allclose(in_cm.rotations, in_m.rotations, atol=1e-9)
    assert np.allclose(motion_global_positions(in_cm), 100 * motion_global_positions(in_m), atol=1e-7)


def test_out_of_reach_targets_stretch_the_leg_without_nan(model):
    sk = model.skeleton
    motion = walk(sk, bend=0.0, lift=0.15)  # straight legs and a 15 cm hop mid-stance
    locked = foot_lock(motion, model.profile, contacts=left_contacts())
    assert np.isfinite(locked.rotations).all()
    hip, knee, ankle = (sk.index(n) for n in ("UpperLeg_L", "LowerLeg_L", "Foot_L"))
    _, P = world(locked)
    target = motion_global_positions(motion)[RUN, ankle].mean(axis=0)
    reach = np.linalg.norm(sk.offsets[knee]) + np.linalg.norm(sk.offsets[ankle])
    to_target = np.linalg.norm(target - P[RUN, hip], axis=-1)
    far = to_target > reach
    assert far.any() and (~far).any()
    reached = np.linalg.norm(P[RUN, ankle] - P[RUN, hip], axis=-1)
    assert np.allclose(reached[far], reach - REACH_EPSILON, atol=1e-9)  # stretched towards the target
    direction = (P[RUN, ankle] - P[RUN, hip]) / reached[:, None]
    aim = (target - P[RUN, hip]) / to_target[:, None]
    assert np.allclose(direction[far], aim[far], atol=1e-9)
    assert np.allclose(P[RUN, ankle][~far], target, atol=1e-9)  # reached where it can be, bending
    line = (P[RUN, ankle] - P[RUN, hip]) / reached[:, None]
    off = P[RUN, knee] - P[RUN, hip]
    off -= (off * line).sum(-1, keepdims=True) * line  # the knee off the hip-ankle line
    assert (off[~far, 2] > 0.01).all()  # the straight knees bend forward (+Z), not backward


def test_contacts_default_to_the_motions_own_and_probabilities_threshold_at_a_half(model):
    motion = walk(model.skeleton)
    own = foot_contacts(
        torch.as_tensor(motion_global_positions(motion)), model.skeleton, model.profile, FPS
    ).numpy()
    assert own.any()
    auto = foot_lock(motion, model.profile)
    assert np.array_equal(auto.rotations, foot_lock(motion, model.profile, contacts=own > 0.5).rotations)
    probs = np.where(left_contacts(), 0.8, 0.3)
    given = foot_lock(motion, model.profile, contacts=left_contacts())
    assert np.array_equal(foot_lock(motion, model.profile, contacts=probs).rotations, given.rotations)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"contacts": np.zeros((FRAMES, 3))}, "contacts must have shape"),
        ({"keep": np.zeros((FRAMES, 4), dtype=bool)}, "keep must have shape"),
        ({"blend_frames": -1}, "blend_frames"),
    ],
)
def test_bad_arguments_are_refused(model, kwargs, message):
    with pytest.raises(ValueError, match=message):
        foot_lock(walk(model.skeleton), model.profile, **kwargs)
