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
from nemf_core.io.formats import MAX_RIG_MAP_ENTRIES
from nemf_core.io.json_motion import shown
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


def _user_index(user: Skeleton) -> dict[str, str]:
    """Normalized name -> the first user joint with it (``presets.normalize_name``), built once per map."""
    index: dict[str, str] = {}
    for name in user.names:
        index.setdefault(normalize_name(name), name)
    return index


def _user_joint(name: str, user: Skeleton, index: dict[str, str]) -> str | None:
    """The user joint called ``name``, matched exactly or else by normalized name (``index``:
    ``_user_index(user)``), in time independent of the rig's size."""
    if name in user.index_of:
        return name
    return index.get(normalize_name(name))


def _not_model_joints(keys: list, model: Skeleton, most: int = 10) -> str:
    """One problem for all the keys of a map that are not model joints: the first ``most`` (each shown
    briefly, ``json_motion.shown``), how many more, and the model's joints once, so that its length
    grows with neither the map's entries nor their size."""
    first = ", ".join(shown(k) for k in keys[:most])
    more = f" and {len(keys) - most:,} more" if len(keys) > most else ""
    verb = "is not a model joint" if len(keys) == 1 else "are not model joints"
    return f"{first}{more} {verb} (the model's are {list(model.names)})"


def _overrides(rig: Mapping, user: Skeleton, model: Skeleton) -> tuple[dict[str, str], list[str], list[str]]:
    """A user map checked name by name: (model joint -> user joint, model joints whose user joint
    ``user`` lacks, problems). Linear in the map's entries plus the rig's joints; each value is shown
    briefly (``json_motion.shown``) and the keys that are not model joints make one problem."""
    found, missing, problems, unknown = {}, [], [], []
    index = _user_index(user)
    for key, value in rig.items():
        if key not in model.index_of:
            unknown.append(key)
        elif not isinstance(value, str):
            problems.append(f"{key!r} must map to a joint name, got {shown(value)}")
        elif (name := _user_joint(value, user, index)) is None:
            missing.append(key)
            problems.append(f"{key!r} -> {shown(value)}: the rig has no joint {shown(value)}")
        else:
            found[key] = name
    if unknown:
        problems.insert(0, _not_model_joints(unknown, model))
    return found, missing, problems


def _check_size(rig: Mapping) -> None:
    """RigMapError for a map of more than ``MAX_RIG_MAP_ENTRIES`` entries, before any is looked at."""
    if len(rig) > MAX_RIG_MAP_ENTRIES:
        raise RigMapError(
            [],
            None,
            f"the rig map has {len(rig):,} entries, more than the limit of {MAX_RIG_MAP_ENTRIES:,} "
            "(one per model joint)",
        )


def check_rig_map(joints: Mapping[str, str], user: Skeleton, model: Skeleton) -> tuple[list[str], list[str]]:
    """(model joints without a user joint, other problems) of a map; both empty when it is valid."""
    unmapped = [m for m in model.names if m not in joints]
    problems = []
    seen: dict[str, str] = {}
    for m, u in joints.items():
        if u not in user.index_of:
            problems.append(f"{m!r} -> {shown(u)}: the rig has no joint {shown(u)}")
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
    Raises ``RigMapError`` naming the model joints left unmapped, the closest preset and the map format;
    a map of more than ``MAX_RIG_MAP_ENTRIES`` entries is refused by its size alone.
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
        _check_size(rig)
        overrides, override_missing, override_problems = _overrides(rig, user, model)
        presets = list(PRESETS.values())
    else:
        raise RigMapError([], None, f"rig must be a preset name or a rig map, got {type(rig).__name__}")
    results = [(p, *_candidate(p, user, model, overrides)) for p in presets]
    if override_problems:
        best = max(results, key=lambda r: (len(r[1]), r[0].known(user)))
        missing = set(override_missing)
        unmapped = [m for m in model.names if m not in best[1] or m in missing]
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

    Raises ``MotionFormatError`` naming the line (invalid JSON), the field (a value not a joint name) or
    ``$`` (not an object, or more than ``MAX_RIG_MAP_ENTRIES`` entries).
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
    if len(doc) > MAX_RIG_MAP_ENTRIES:
        raise MotionFormatError(
            f"a rig map has at most {MAX_RIG_MAP_ENTRIES:,} entries (one per model joint), this one {len(doc):,}",
            field="$",
            source=source,
        )
    for key, value in doc.items():
        if not isinstance(value, str) or not value:
            raise MotionFormatError(
                f"must be the name of the user joint that stands for {shown(key)}, got {shown(value)}",
                field=key if len(key) <= 64 else "$",
                source=source,
            )
    return dict(doc)


__all__ = ["RigMap", "check_rig_map", "load_rig_map", "resolve_rig"]
