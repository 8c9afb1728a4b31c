"""Stock rigs of each preset, built from the model's skeleton: for tests and the benchmark.

A stock rig stands in a T (or an A: arms turned 45 degrees down at the shoulders) facing +Z with Y up
and its left at +X, toes 4 cm above the floor at height 0 (before any up-axis change). Every bone that
stands for a model bone has the model bone's length; a preset's extra joints split a model bone
(Mixamo's Spine1 halfway up the chest bone), sit at a model joint (CMU's LHipJoint and LowerBack at the
hips) or hang off it (fingers, twist bones, end joints), so a motion retargeted onto a stock rig looks
like the model's. Leaf joints get End Sites along their bones.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nemf_core.motion.axes import axis_change
from nemf_core.motion.skeleton import Skeleton, unit_factor
from nemf_core.rig.presets import MODEL_JOINTS, PRESETS, normalize_name

TOE_HEIGHT = 0.04
"""Metres from the floor to the toe joints at rest (the dataset's standing toes)."""

A_POSE_DEGREES = 45.0
"""How far the A pose turns the arms down from the T pose, at the shoulder joints."""

_DIRECTIONS = {
    "Spine": (0.0, 1.0, 0.0),
    "Chest": (0.0, 1.0, 0.0),
    "Neck": (0.0, 1.0, 0.0),
    "Head": (0.0, 1.0, 0.0),
    "Shoulder": (0.36, 0.93, 0.0),
    "UpperArm": (1.0, 0.0, 0.0),
    "LowerArm": (1.0, 0.0, 0.0),
    "Hand": (1.0, 0.0, 0.0),
    "UpperLeg": (0.95, -0.32, 0.0),
    "LowerLeg": (0.0, -1.0, 0.0),
    "Foot": (0.0, -1.0, 0.0),
    "Toes": (0.0, -0.64, 0.77),
}
"""Rest direction (Y up, +Z forward, left +X) of the bone that ends at each model joint, left side; the
right side mirrors x. The shoulder, hip and foot angles are the dataset's."""

HEAD_TOP = 0.15
"""Metres from the head joint to the top of the head (the head's End Site or end joint)."""

END_LENGTH = 0.05
"""Metres of the End Site at a leaf joint other than the head, along its bone."""

_Joint = tuple[str, str | None, np.ndarray]  # name, parent name, rest position (metres, Y up)


def t_pose(model: Skeleton) -> dict[str, np.ndarray]:
    """World rest positions (3,) in metres, Y up, of the model's joints standing in a T pose with the
    model's bone lengths (the module docstring's frame)."""
    missing = [n for n in MODEL_JOINTS if n not in model.index_of]
    if missing:
        raise ValueError(f"stock rigs are built from the model's skeleton; this one lacks {missing}")
    k = unit_factor(model.units, "m")
    pos = {"Hips": np.zeros(3)}
    for name in MODEL_JOINTS[1:]:
        j = model.index(name)
        limb, _, side = name.partition("_")
        direction = np.array(_DIRECTIONS[limb])
        if side == "R":
            direction[0] = -direction[0]
        length = np.linalg.norm(model.offsets[j]) * k
        pos[name] = pos[model.names[model.parents[j]]] + length / np.linalg.norm(direction) * direction
    floor = min(p[1] for p in pos.values()) - TOE_HEIGHT
    return {n: p - np.array([0.0, floor, 0.0]) for n, p in pos.items()}


def _mid(a: np.ndarray, b: np.ndarray, f: float = 0.5) -> np.ndarray:
    return a + f * (b - a)


_SIDES = (("L", "Left", "left", 1.0), ("R", "Right", "right", -1.0))
_UP = np.array([0.0, 1.0, 0.0])
_FORWARD = np.array([0.0, 0.0, 1.0])


def _model(P: dict[str, np.ndarray]) -> list[_Joint]:
    names = MODEL_JOINTS
    parents = ("", "Hips", "Spine", "Chest", "Neck", "Chest", "Shoulder_L", "UpperArm_L", "LowerArm_L")
    parents += ("Chest", "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hips", "UpperLeg_L", "LowerLeg_L")
    parents += ("Foot_L", "Hips", "UpperLeg_R", "LowerLeg_R", "Foot_R")
    return [(n, p or None, P[n]) for n, p in zip(names, parents)]


def _mixamo(P: dict[str, np.ndarray]) -> list[_Joint]:
    out: list[_Joint] = [
        ("Hips", None, P["Hips"]),
        ("Spine", "Hips", P["Spine"]),
        ("Spine1", "Spine", _mid(P["Spine"], P["Chest"])),
        ("Spine2", "Spine1", P["Chest"]),
        ("Neck", "Spine2", P["Neck"]),
        ("Head", "Neck", P["Head"]),
        ("HeadTop_End", "Head", P["Head"] + HEAD_TOP * _UP),
    ]
    for s, side, _, x in _SIDES:
        hand = P[f"Hand_{s}"]
        out += [
            (f"{side}Shoulder", "Spine2", P[f"Shoulder_{s}"]),
            (f"{side}Arm", f"{side}Shoulder", P[f"UpperArm_{s}"]),
            (f"{side}ForeArm", f"{side}Arm", P[f"LowerArm_{s}"]),
            (f"{side}Hand", f"{side}ForeArm", hand),
            (f"{side}HandThumb1", f"{side}Hand", hand + np.array([0.03 * x, 0.0, 0.03])),
            (f"{side}HandIndex1", f"{side}Hand", hand + np.array([0.09 * x, 0.0, 0.02])),
            (f"{side}HandIndex2", f"{side}HandIndex1", hand + np.array([0.12 * x, 0.0, 0.02])),
        ]
    for s, side, _, _ in _SIDES:
        out += [
            (f"{side}UpLeg", "Hips", P[f"UpperLeg_{s}"]),
            (f"{side}Leg", f"{side}UpLeg", P[f"LowerLeg_{s}"]),
            (f"{side}Foot", f"{side}Leg", P[f"Foot_{s}"]),
            (f"{side}ToeBase", f"{side}Foot", P[f"Toes_{s}"]),
            (f"{side}Toe_End", f"{side}ToeBase", P[f"Toes_{s}"] + END_LENGTH * _FORWARD),
        ]
    return [(f"mixamorig:{n}", p and f"mixamorig:{p}", x) for n, p, x in out]


def _unreal(P: dict[str, np.ndarray]) -> list[_Joint]:
    out: list[_Joint] = [
        ("root", None, P["Hips"] * np.array([1.0, 0.0, 1.0])),
        ("pelvis", "root", P["Hips"]),
        ("spine_01", "pelvis", P["Spine"]),
        ("spine_02", "spine_01", _mid(P["Spine"], P["Chest"])),
        ("spine_03", "spine_02", P["Chest"]),
    ]
    for s, _, _, _ in _SIDES:
        t = s.lower()
        out += [
            (f"clavicle_{t}", "spine_03", P[f"Shoulder_{s}"]),
            (f"upperarm_{t}", f"clavicle_{t}", P[f"UpperArm_{s}"]),
            (f"lowerarm_{t}", f"upperarm_{t}", P[f"LowerArm_{s}"]),
            (f"hand_{t}", f"lowerarm_{t}", P[f"Hand_{s}"]),
            (f"upperarm_twist_01_{t}", f"upperarm_{t}", _mid(P[f"UpperArm_{s}"], P[f"LowerArm_{s}"])),
        ]
    out += [("neck_01", "spine_03", P["Neck"]), ("head", "neck_01", P["Head"])]
    for s, _, _, _ in _SIDES:
        t = s.lower()
        out += [
            (f"thigh_{t}", "pelvis", P[f"UpperLeg_{s}"]),
            (f"calf_{t}", f"thigh_{t}", P[f"LowerLeg_{s}"]),
            (f"foot_{t}", f"calf_{t}", P[f"Foot_{s}"]),
            (f"ball_{t}", f"foot_{t}", P[f"Toes_{s}"]),
        ]
    return out


def _cmu(P: dict[str, np.ndarray]) -> list[_Joint]:
    out: list[_Joint] = [("Hips", None, P["Hips"])]
    for s, side, _, _ in _SIDES:
        out += [
            (f"{s}HipJoint", "Hips", P["Hips"]),
            (f"{side}UpLeg", f"{s}HipJoint", P[f"UpperLeg_{s}"]),
            (f"{side}Leg", f"{side}UpLeg", P[f"LowerLeg_{s}"]),
            (f"{side}Foot", f"{side}Leg", P[f"Foot_{s}"]),
            (f"{side}ToeBase", f"{side}Foot", P[f"Toes_{s}"]),
        ]
    out += [
        ("LowerBack", "Hips", P["Hips"]),
        ("Spine", "LowerBack", P["Spine"]),
        ("Spine1", "Spine", P["Chest"]),
        ("Neck", "Spine1", P["Neck"]),
        ("Neck1", "Neck", _mid(P["Neck"], P["Head"])),
        ("Head", "Neck1", P["Head"]),
    ]
    for s, side, _, x in _SIDES:
        hand = P[f"Hand_{s}"]
        out += [
            (f"{side}Shoulder", "Spine1", P[f"Shoulder_{s}"]),
            (f"{side}Arm", f"{side}Shoulder", P[f"UpperArm_{s}"]),
            (f"{side}ForeArm", f"{side}Arm", P[f"LowerArm_{s}"]),
            (f"{side}Hand", f"{side}ForeArm", hand),
            (f"{side}FingerBase", f"{side}Hand", hand + np.array([0.06 * x, 0.0, 0.0])),
            (f"{side}HandIndex1", f"{side}FingerBase", hand + np.array([0.09 * x, 0.0, 0.0])),
            (f"{s}Thumb", f"{side}Hand", hand + np.array([0.03 * x, 0.0, 0.03])),
        ]
    return out


def _lafan1(P: dict[str, np.ndarray]) -> list[_Joint]:
    out: list[_Joint] = [("Hips", None, P["Hips"])]
    for s, side, _, _ in _SIDES:
        out += [
            (f"{side}UpLeg", "Hips", P[f"UpperLeg_{s}"]),
            (f"{side}Leg", f"{side}UpLeg", P[f"LowerLeg_{s}"]),
            (f"{side}Foot", f"{side}Leg", P[f"Foot_{s}"]),
            (f"{side}Toe", f"{side}Foot", P[f"Toes_{s}"]),
        ]
    out += [
        ("Spine", "Hips", P["Spine"]),
        ("Spine1", "Spine", _mid(P["Spine"], P["Chest"])),
        ("Spine2", "Spine1", P["Chest"]),
        ("Neck", "Spine2", P["Neck"]),
        ("Head", "Neck", P["Head"]),
    ]
    for s, side, _, _ in _SIDES:
        out += [
            (f"{side}Shoulder", "Spine2", P[f"Shoulder_{s}"]),
            (f"{side}Arm", f"{side}Shoulder", P[f"UpperArm_{s}"]),
            (f"{side}ForeArm", f"{side}Arm", P[f"LowerArm_{s}"]),
            (f"{side}Hand", f"{side}ForeArm", P[f"Hand_{s}"]),
        ]
    return out


def _smpl(P: dict[str, np.ndarray]) -> list[_Joint]:
    out: list[_Joint] = [("pelvis", None, P["Hips"])]
    for s, _, side, _ in _SIDES:
        out += [
            (f"{side}_hip", "pelvis", P[f"UpperLeg_{s}"]),
            (f"{side}_knee", f"{side}_hip", P[f"LowerLeg_{s}"]),
            (f"{side}_ankle", f"{side}_knee", P[f"Foot_{s}"]),
            (f"{side}_foot", f"{side}_ankle", P[f"Toes_{s}"]),
        ]
    out += [
        ("spine1", "pelvis", P["Spine"]),
        ("spine2", "spine1", _mid(P["Spine"], P["Chest"])),
        ("spine3", "spine2", P["Chest"]),
        ("neck", "spine3", P["Neck"]),
        ("head", "neck", P["Head"]),
    ]
    for s, _, side, x in _SIDES:
        out += [
            (f"{side}_collar", "spine3", P[f"Shoulder_{s}"]),
            (f"{side}_shoulder", f"{side}_collar", P[f"UpperArm_{s}"]),
            (f"{side}_elbow", f"{side}_shoulder", P[f"LowerArm_{s}"]),
            (f"{side}_wrist", f"{side}_elbow", P[f"Hand_{s}"]),
            (f"{side}_hand", f"{side}_wrist", P[f"Hand_{s}"] + np.array([0.08 * x, 0.0, 0.0])),
        ]
    return out


_BUILDERS: dict[str, Callable[[dict[str, np.ndarray]], list[_Joint]]] = {
    "model": _model,
    "mixamo": _mixamo,
    "unreal": _unreal,
    "cmu": _cmu,
    "lafan1": _lafan1,
    "smpl": _smpl,
}


def _rotation_z(degrees: float) -> np.ndarray:
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def stock_skeleton(
    model: Skeleton,
    preset: str,
    pose: str = "T",
    units: str = "cm",
    up_axis: str = "y",
    euler_order: str = "ZXY",
) -> Skeleton:
    """The ``preset``'s stock rig (module docstring) in ``units`` and ``up_axis`` with every joint's
    Euler order ``euler_order``; ``pose`` ``"T"`` or ``"A"``. ``model``: the model's skeleton (its bone
    lengths). Joint names: the preset's first candidates plus its extra joints (the full 31-joint
    CMU rig, ``mixamorig:`` names with Spine1 and a few fingers, Unreal's static ``root`` at the floor,
    spine_01..03 and an upper-arm twist bone, ...)."""
    if preset not in _BUILDERS:
        raise ValueError(f"unknown preset {preset!r}; stock rigs exist for {sorted(_BUILDERS)}")
    if pose not in ("T", "A"):
        raise ValueError(f"pose must be 'T' or 'A', got {pose!r}")
    joints = _BUILDERS[preset](t_pose(model))
    names = [n for n, _, _ in joints]
    index = {n: i for i, n in enumerate(names)}
    parents = [index[p] if p is not None else -1 for _, p, _ in joints]
    pos = np.stack([x for _, _, x in joints])
    children = [[c for c, p in enumerate(parents) if p == j] for j in range(len(names))]
    leaves = [j for j in range(len(names)) if not children[j]]
    ends = []
    for j in leaves:
        bone = pos[j] - pos[parents[j]]
        if normalize_name(names[j]) == "head":
            ends.append(HEAD_TOP * _UP)
        else:
            ends.append(
                END_LENGTH * bone / np.linalg.norm(bone) if np.linalg.norm(bone) > 0 else END_LENGTH * _UP
            )
    ends = np.array(ends)
    if pose == "A":
        for s, _, _, x in _SIDES:
            wanted = normalize_name(PRESETS[preset].candidates[f"UpperArm_{s}"][0])
            shoulder = next(i for i, n in enumerate(names) if normalize_name(n) == wanted)
            R = _rotation_z(-A_POSE_DEGREES * x)
            below = _descendants(parents, shoulder)
            pos[below] = (pos[below] - pos[shoulder]) @ R.T + pos[shoulder]
            for i, j in enumerate(leaves):
                if j in below:
                    ends[i] = R @ ends[i]
    offsets = pos.copy()
    offsets[1:] -= pos[parents[1:]]
    k = unit_factor("m", units)
    C = axis_change("y", up_axis)
    return Skeleton(
        names=tuple(names),
        parents=tuple(parents),
        offsets=offsets @ C.T * k,
        end_site_parents=tuple(leaves),
        end_sites=ends.reshape(-1, 3) @ C.T * k,
        euler_orders=(euler_order,) * len(names),
        units=units,
        up_axis=up_axis,
    )


def _descendants(parents: list[int], j: int) -> list[int]:
    """The joints below ``j`` (not ``j`` itself), in joint order."""
    below: set[int] = set()
    for c, p in enumerate(parents):
        if p == j or p in below:
            below.add(c)
    return sorted(below)


__all__ = ["A_POSE_DEGREES", "TOE_HEIGHT", "stock_skeleton", "t_pose"]
