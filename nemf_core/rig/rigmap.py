"""Rig maps: which user joint stands for each model joint, found by preset or given, and checked.

A map is valid when every model joint has a user joint, those user joints exist and are distinct, and
the map keeps the hierarchy: the nearest mapped user joint above a model joint's user joint is its
model parent's user joint (so Spine's user joint lies below Hips', with nothing mapped in between).
Unmapped user joints may sit anywhere: above the hips (a static root), on the path between two mapped
joints (extra spine joints) or off every path (fingers, twist bones); ``nemf_core.rig.retarget`` says
what becomes of them.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from nemf_core.errors import MotionFormatError, RigMapError
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rig.presets import PRESETS, Preset, normalize_name

AUTO = "auto"
USER = "user"
"""``RigMap.preset`` of a map that a user's joints completed or changed."""


@dataclass(frozen=True)
class RigMap:
    """A checked map of a user rig onto the model's skeleton.

    preset: the preset that named the joints, or ``"user"`` when a user map took part.
    joints: model joint -> user joint, for every model joint.
    """

    preset: str
    joints: dict[str, str]

    def to_dict(self) -> dict[str, str]:
        """The map in the rig map file format (model joint -> user joint)."""
        return dict(self.joints)


def _user_joint(name: str, user: Skeleton) -> str | None:
    """The user joint called ``name``, matched exactly or else by normalized name."""
    if name in user.index_of:
        return name
    key = normalize_name(name)
    return next((n for n in user.names if normalize_name(n) == key), None)


def _overrides(rig: Mapping, user: Skeleton, model: Skeleton) -> tuple[dict[str, str], list[str], list[str]]:
    """A user map checked name by name: (model joint -> user joint, model joints whose user joint
    ``user`` lacks, problems)."""
    found, missing, problems = {}, [], []
    for key, value in rig.items():
        if key not in model.index_of:
            problems.append(f"{key!r} is not a model joint (the model's are {list(model.names)})")
        elif not isinstance(value, str):
            problems.append(f"{key!r} must map to a joint name, got {value!r}")
        elif (name := _user_joint(value, user)) is None:
            missing.append(key)
            problems.append(f"{key!r} -> {value!r}: the rig has no joint {value!r}")
        else:
            found[key] = name
    return found, missing, problems


def check_rig_map(joints: Mapping[str, str], user: Skeleton, model: Skeleton) -> tuple[list[str], list[str]]:
    """(model joints without a user joint, other problems) of a map; both empty when it is valid."""
    unmapped = [m for m in model.names if m not in joints]
    problems = []
    seen: dict[str, str] = {}
    for m, u in joints.items():
        if u not in user.index_of:
            problems.append(f"{m!r} -> {u!r}: the rig has no joint {u!r}")
        elif u in seen:
            problems.append(f"{seen[u]!r} and {m!r} both map to {u!r}")
        else:
            seen[u] = m
    if problems or unmapped:
        return unmapped, problems
    of_user = {user.index(u): m for m, u in joints.items()}
    for m, parent in zip(model.names, model.parents):
        u = user.index(joints[m])
        above = user.parents[u]
        while above >= 0 and above not in of_user:
            above = user.parents[above]
        expected = None if parent < 0 else model.names[parent]
        got = of_user.get(above)
        if got != expected:
            if expected is None:
                problems.append(f"{m!r} -> {joints[m]!r} lies below {user.names[above]!r}, mapped to {got!r}")
            else:
                where = f"{user.names[above]!r} (mapped to {got!r})" if above >= 0 else "no mapped joint"
                problems.append(
                    f"{m!r} -> {joints[m]!r}: the nearest mapped joint above it is {where}, "
                    f"not {joints[expected]!r} (mapped to its model parent {expected!r})"
                )
    return unmapped, problems


def _candidate(preset: Preset, user: Skeleton, model: Skeleton, overrides: dict[str, str]):
    joints = {m: u for m, u in preset.match(user).items() if m in model.index_of}
    joints.update(overrides)
    joints = {m: joints[m] for m in model.names if m in joints}
    unmapped, problems = check_rig_map(joints, user, model)
    return joints, unmapped, problems


def resolve_rig(user: Skeleton, model: Skeleton, rig: str | Mapping[str, str] | None = AUTO) -> RigMap:
    """The map of ``user``'s joints onto ``model``'s.

    rig: ``"auto"`` (or ``None``) tries every preset and takes one that maps every model joint validly:
        the model's own if it does, else the one that knows most of the rig's joint names (ties: the
        order of ``PRESETS``); a preset name forces that preset; a mapping model joint -> user joint
        overrides or completes what ``"auto"`` finds (it may name only the joints the presets miss).
    Raises ``RigMapError`` naming the model joints left unmapped, the closest preset and the map format.
    """
    overrides: dict[str, str] = {}
    override_missing: list[str] = []
    override_problems: list[str] = []
    if rig is None or rig == AUTO:
        presets = list(PRESETS.values())
    elif isinstance(rig, str):
        if rig not in PRESETS:
            known = ", ".join([AUTO, *PRESETS])
            raise RigMapError([], None, f"unknown rig preset {rig!r}; use one of {known} or a rig map")
        presets = [PRESETS[rig]]
    elif isinstance(rig, Mapping):
        overrides, override_missing, override_problems = _overrides(rig, user, model)
        presets = list(PRESETS.values())
    else:
        raise RigMapError([], None, f"rig must be a preset name or a rig map, got {type(rig).__name__}")
    results = [(p, *_candidate(p, user, model, overrides)) for p in presets]
    if override_problems:
        best = max(results, key=lambda r: (len(r[1]), r[0].known(user)))
        unmapped = [m for m in model.names if m not in best[1] or m in override_missing]
        raise RigMapError(unmapped, best[0].name, "; ".join(override_problems))
    valid = [r for r in results if not r[2] and not r[3]]
    if valid:
        model_own = [r for r in valid if r[0].name == "model"]
        preset, joints, _, _ = model_own[0] if model_own else max(valid, key=lambda r: r[0].known(user))
        return RigMap(USER if overrides else preset.name, joints)
    best = max(results, key=lambda r: (len(r[1]) - len(r[3]), r[0].known(user)))
    preset, joints, unmapped, problems = best
    raise RigMapError(unmapped, preset.name if joints else None, "; ".join(problems))


def load_rig_map(path: str | Path) -> dict[str, str]:
    """A rig map file: a JSON object model joint -> user joint, e.g. ``{"Hips": "pelvis", ...}``.

    Raises ``MotionFormatError`` naming the line (invalid JSON) or the field (a value not a joint name).
    """
    source = str(path)
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise MotionFormatError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", source=source) from None
    except json.JSONDecodeError as exc:
        raise MotionFormatError(
            f"invalid JSON: {exc.msg} (column {exc.colno})", line=exc.lineno, source=source
        ) from None
    if not isinstance(doc, dict):
        raise MotionFormatError(
            f"a rig map must be a JSON object model joint -> user joint, e.g. {RigMapError.MAP_FORMAT}",
            field="$",
            source=source,
        )
    for key, value in doc.items():
        if not isinstance(value, str) or not value:
            raise MotionFormatError(
                f"must be the name of the user joint that stands for {key!r}, got {value!r}",
                field=key,
                source=source,
            )
    return dict(doc)


__all__ = ["RigMap", "check_rig_map", "load_rig_map", "resolve_rig"]
