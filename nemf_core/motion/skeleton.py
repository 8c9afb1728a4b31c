"""The skeleton: joint names, parents, rest offsets and End Sites, for any hierarchy."""

from __future__ import annotations

import dataclasses
import unicodedata
from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from nemf_core.rotations.euler import TAIT_BRYAN_ORDERS

# Joint translations that move by less than this (in the skeleton's units) over a motion are rigid bones:
# the BVH reader folds them into the offsets, and ``ops.drop_root`` treats them as the rest pose.
FOLD_TOLERANCE = 1e-6

MAX_JOINTS = 1024
"""Most joints a skeleton read from a file or a request may have; the readers refuse more, naming the
line or field. Rigs have tens to a few hundred (the bundled model's 21, Mixamo's 65); past this, per-joint
work stops being cheap (forward kinematics builds a (J, J) chain matrix, 8 MB at 1,024 joints). A
hierarchy is therefore at most this deep (a chain); nothing walks it recursively."""

_UNWRITABLE = {  # Unicode categories a joint name may not contain, and why
    "Cs": "a lone surrogate, which UTF-8 cannot encode",
    "Cc": "a control character",
    "Zl": "a line separator",
    "Zp": "a paragraph separator",
}


def check_joint_name(name: object) -> str:
    """``name`` if it can name a joint in every format this project reads and writes, else ``ValueError``
    saying why. A joint name is a non-empty string that UTF-8 can encode (no lone surrogate such as
    ``"\\ud83d"``), without control characters or line breaks, its words separated by single spaces
    (what a BVH ``JOINT`` line reads back) and not ending in ``{`` (a BVH line would open a block)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a joint name must be a non-empty string, got {name!r}")
    if not name.isprintable():  # fast path: printable names have none of _UNWRITABLE
        bad = next((c for c in name if unicodedata.category(c) in _UNWRITABLE), None)
        if bad is not None:
            raise ValueError(f"joint name {name!r} has {bad!r}, {_UNWRITABLE[unicodedata.category(bad)]}")
    words = name.split()
    if " ".join(words) != name:
        raise ValueError(
            f"joint name {name!r} must have its words separated by single spaces, none at either end"
        )
    if words[-1] == "{":
        raise ValueError(f"joint name {name!r} must not end with '{{' (a BVH block opener)")
    return name


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy in depth-first order (every parent comes before its children).

    names: J joint names, unique, each one that ``check_joint_name`` accepts.
    parents: J parent indices, ``-1`` for the root (joint 0, the only root).
    offsets: (J, 3) rest translation of each joint from its parent, in ``units``. The root's offset is
        its rest position, used only when a motion gives no root positions.
    end_sites: (E, 3) offsets of End Sites from their joint; ``end_site_parents`` (E,) says which joint.
    euler_orders: J rotation channel orders (``"ZXY"`` etc.), used when writing BVH.
    units: length unit of offsets and positions, ``"m"`` or ``"cm"`` (or any name; see ``UNIT_SCALE``).
    up_axis: ``"y"`` or ``"z"``.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    end_site_parents: tuple[int, ...] = ()
    end_sites: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    euler_orders: tuple[str, ...] = ()
    units: str = "cm"
    up_axis: str = "y"

    def __post_init__(self) -> None:
        J = len(self.names)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        object.__setattr__(self, "offsets", np.asarray(self.offsets, dtype=np.float64).reshape(J, 3))
        object.__setattr__(self, "end_site_parents", tuple(int(p) for p in self.end_site_parents))
        E = len(self.end_site_parents)
        object.__setattr__(self, "end_sites", np.asarray(self.end_sites, dtype=np.float64).reshape(E, 3))
        orders = tuple(o.upper() if isinstance(o, str) else o for o in self.euler_orders) or ("ZXY",) * J
        object.__setattr__(self, "euler_orders", orders)
        object.__setattr__(self, "up_axis", self.up_axis.lower())
        self._validate()

    def _validate(self) -> None:
        J = len(self.names)
        if J == 0:
            raise ValueError("a skeleton needs at least one joint")
        for name in self.names:
            check_joint_name(name)
        if len(set(self.names)) != J:
            dupes = sorted(n for n, k in Counter(self.names).items() if k > 1)
            raise ValueError(f"duplicate joint names: {dupes}")
        if len(self.parents) != J or len(self.euler_orders) != J:
            raise ValueError(f"names, parents and euler_orders need {J} entries each")
        bad_orders = [o for o in self.euler_orders if o not in TAIT_BRYAN_ORDERS]
        if bad_orders:
            raise ValueError(f"euler_orders must be Euler orders like 'ZXY', got {bad_orders}")
        if self.parents[0] != -1:
            raise ValueError(f"joint 0 ({self.names[0]!r}) must be the root (parent -1)")
        for j, p in enumerate(self.parents[1:], start=1):
            if not 0 <= p < j:
                raise ValueError(
                    f"joint {j} ({self.names[j]!r}) has parent {p}; parents must precede children"
                )
        for p in self.end_site_parents:
            if not 0 <= p < J:
                raise ValueError(f"End Site parent {p} out of range for {J} joints")
        if self.up_axis not in ("y", "z"):
            raise ValueError(f"up_axis must be 'y' or 'z', got {self.up_axis!r}")
        if not np.isfinite(self.offsets).all() or not np.isfinite(self.end_sites).all():
            raise ValueError("skeleton offsets must be finite")

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @cached_property
    def index_of(self) -> dict[str, int]:
        """Joint name -> index, for look-ups in O(1)."""
        return {name: j for j, name in enumerate(self.names)}

    def index(self, name: str) -> int:
        """Index of the joint called ``name``; KeyError naming the joint if absent."""
        try:
            return self.index_of[name]
        except KeyError:
            raise KeyError(f"unknown joint {name!r}; this skeleton has {list(self.names)}") from None

    @cached_property
    def _children(self) -> tuple[tuple[int, ...], ...]:
        kids: list[list[int]] = [[] for _ in self.names]
        for c, p in enumerate(self.parents[1:], start=1):
            kids[p].append(c)
        return tuple(tuple(k) for k in kids)

    def children(self, j: int) -> list[int]:
        """The joints whose parent is ``j``, in joint order."""
        return list(self._children[j])

    def edges(self) -> list[tuple[int, int]]:
        """(parent, child) pairs, one per non-root joint, in joint order."""
        return [(p, c) for c, p in enumerate(self.parents) if p >= 0]

    def scaled(self, factor: float, units: str) -> Skeleton:
        """The same skeleton with every length multiplied by ``factor`` and labelled ``units``."""
        return self.replace(offsets=self.offsets * factor, end_sites=self.end_sites * factor, units=units)

    def replace(self, **changes) -> Skeleton:
        """A copy with some fields changed (validated like a new one)."""
        return dataclasses.replace(self, **changes)

    def same_topology(self, other: Skeleton) -> bool:
        """True when both have the same joint names in the same order with the same parents."""
        return self.names == other.names and self.parents == other.parents

    def same_rig(self, other: Skeleton, atol_m: float = 1e-6) -> bool:
        """True when a motion on one is a motion on the other as it is: the same topology, up axis and
        rest offsets (compared in metres, within ``atol_m``). Same names alone are not enough: a Z-up
        document or one with other bone lengths needs retargeting."""
        if not self.same_topology(other) or self.up_axis != other.up_axis:
            return False
        if self.units == other.units:
            scale = UNIT_SCALE.get(self.units, 1.0)
            mine, theirs = self.offsets * scale, other.offsets * scale
        elif self.units in UNIT_SCALE and other.units in UNIT_SCALE:
            mine, theirs = self.offsets * UNIT_SCALE[self.units], other.offsets * UNIT_SCALE[other.units]
        else:
            return False
        return bool(np.allclose(mine, theirs, rtol=0.0, atol=atol_m))

    def to_dict(self) -> dict:
        """JSON-ready description (the ``skeleton`` block of the JSON motion format)."""
        return {
            "joints": list(self.names),
            "parents": list(self.parents),
            "offsets": self.offsets.tolist(),
            "end_sites": [
                {"joint": self.names[p], "offset": o.tolist()}
                for p, o in zip(self.end_site_parents, self.end_sites)
            ],
            "euler_orders": list(self.euler_orders),
            "units": self.units,
            "up_axis": self.up_axis,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Skeleton:
        names = list(d["joints"])
        ends = d.get("end_sites", [])
        lookup = {n: i for i, n in enumerate(names)}
        try:
            end_parents = [lookup[e["joint"]] for e in ends]
        except KeyError as exc:
            raise ValueError(f"End Site names unknown joint {exc.args[0]!r}") from None
        return cls(
            names=tuple(names),
            parents=tuple(d["parents"]),
            offsets=np.asarray(d["offsets"], dtype=np.float64),
            end_site_parents=tuple(end_parents),
            end_sites=np.asarray([e["offset"] for e in ends], dtype=np.float64).reshape(-1, 3),
            euler_orders=tuple(d.get("euler_orders", ())),
            units=d.get("units", "m"),
            up_axis=d.get("up_axis", "y"),
        )


UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
"""Metres per unit, for the unit names this project converts between."""


def unit_factor(src: str, dst: str) -> float:
    """Multiplier that converts lengths in ``src`` units to ``dst`` units."""
    try:
        return UNIT_SCALE[src] / UNIT_SCALE[dst]
    except KeyError as exc:
        raise ValueError(f"unknown length unit {exc.args[0]!r}; known: {sorted(UNIT_SCALE)}") from None
