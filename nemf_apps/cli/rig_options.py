"""Options the task commands share: the rig map (``--rig``) and the conventions results are written in
(``--out-units``, ``--out-up-axis``, ``--rotation-format``).

Every value is checked by :func:`parse_rig` and :meth:`OutputOptions.check` before any model loads (a
``ValueError``, which ``user_errors`` turns into one ``error:`` line). The core is imported inside the
functions, so ``nemf --help`` stays free of torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from nemf_core.io.formats import ROTATION_FORMATS, check_output_path

OUT_UNITS = ("m", "cm", "mm", "in", "ft")
UP_AXES = ("y", "z")
PRESET_NAMES = "model, mixamo, unreal, cmu, lafan1, smpl"  # for help text only: parse_rig checks PRESETS
BVH_UNITS = "cm"
"""The length unit of every BVH a command writes unless ``--out-units`` says otherwise."""

RigOpt = Annotated[
    str,
    typer.Option(
        "--rig",
        metavar="auto|PRESET|MAP.json",
        help="how the input's joints map onto the model's: auto (recognise a preset by joint names), "
        f"a preset ({PRESET_NAMES}; see `nemf rigs`) or a JSON rig map file {{model joint: your joint}}",
    ),
]
OutUnitsOpt = Annotated[
    str | None,
    typer.Option(
        help=f"length unit of the written results: {', '.join(OUT_UNITS)} "
        f"(default: the input's; a BVH is written in {BVH_UNITS}, a .glb in m)"
    ),
]
OutUpAxisOpt = Annotated[
    str | None,
    typer.Option(help="up axis of the written results: y or z (default: the input's; a .glb is always y up)"),
]
RotationFormatOpt = Annotated[
    str | None,
    typer.Option(
        help=f"rotations in JSON results: {', '.join(ROTATION_FORMATS)} (default: quat_wxyz)",
    ),
]


def parse_rig(value: str) -> str | dict[str, str]:
    """What ``--rig`` passes to a task's ``rig=``: a path ending in ``.json`` read as a rig map file
    (``load_rig_map``: MotionFormatError on a bad file), else ``"auto"`` or a preset name; anything else
    is a ValueError listing the presets."""
    from nemf_core.rig import PRESETS, load_rig_map

    if value.lower().endswith(".json"):
        if not Path(value).is_file():
            raise ValueError(f"--rig: rig map file {value!r} not found")
        return load_rig_map(value)
    if value == "auto" or value in PRESETS:
        return value
    raise ValueError(
        f"--rig: unknown rig {value!r}; use auto, a preset ({', '.join(PRESETS)}) or a rig map file (.json)"
    )


@dataclass(frozen=True)
class OutputOptions:
    """The conventions results are written in; None keeps the result's own (the input's)."""

    units: str | None = None
    up_axis: str | None = None
    rotation_format: str | None = None

    def check(self) -> OutputOptions:
        """Itself, when every value is one the writers take (else ValueError naming the option)."""
        if self.units is not None and self.units not in OUT_UNITS:
            raise ValueError(
                f"--out-units: unknown length unit {self.units!r}; use one of {', '.join(OUT_UNITS)}"
            )
        if self.up_axis is not None and self.up_axis.lower() not in UP_AXES:
            raise ValueError(f"--out-up-axis: must be y or z, got {self.up_axis!r}")
        if self.rotation_format is not None and self.rotation_format not in ROTATION_FORMATS:
            raise ValueError(
                f"--rotation-format: unknown rotation format {self.rotation_format!r}; "
                f"use one of {', '.join(ROTATION_FORMATS)}"
            )
        return self

    def save(self, motion, dst: Path) -> None:
        """Write ``motion`` by ``dst``'s extension: in ``units`` (a BVH: ``BVH_UNITS`` unless given), then
        turned to ``up_axis``; a JSON with ``rotation_format``; a .glb as its writer does (metres, Y up)."""
        from nemf_core.io import save_motion

        suffix = check_output_path(dst)
        units = self.units or (BVH_UNITS if suffix == ".bvh" else None)
        if units is not None:
            motion = motion.to_units(units)
        if self.up_axis is not None:
            from nemf_core.motion.axes import to_up_axis

            motion = to_up_axis(motion, self.up_axis.lower())
        options = (
            {"rotation_format": self.rotation_format} if suffix == ".json" and self.rotation_format else {}
        )
        save_motion(motion, dst, **options)


__all__ = [
    "BVH_UNITS",
    "OUT_UNITS",
    "OutUnitsOpt",
    "OutUpAxisOpt",
    "OutputOptions",
    "RigOpt",
    "RotationFormatOpt",
    "parse_rig",
]
