"""Every exception the library raises for bad input: one home, each a ``ValueError``.

``service/problems.py`` maps these to HTTP problem documents, ``nemf_apps/cli/errors.py`` to one line on
stderr; both catch them here.
"""


class MotionFormatError(ValueError):
    """A motion document or file is malformed.

    ``where`` names the place: a line number for text files (``line``), or a field path such as
    ``rotations[12][3]`` for JSON documents.
    """

    def __init__(
        self, message: str, *, line: int | None = None, field: str | None = None, source: str | None = None
    ):
        self.line = line
        self.field = field
        self.source = source
        self.reason = message
        where = []
        if source:
            where.append(str(source))
        if line is not None:
            where.append(f"line {line}")
        if field:
            where.append(field)
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


class BVHError(MotionFormatError):
    """A BVH file is malformed; ``line`` is the 1-based line number of the problem."""


class CheckpointError(ValueError):
    """A checkpoint file is missing, not a NeMF checkpoint, or lacks a needed part."""


class SkeletonMismatchError(ValueError):
    """A motion's skeleton is not the one the model was trained on."""


class TaskInputError(ValueError):
    """A motion task's input is well formed but cannot be used (too long, animated bone lengths, ...)."""


class UnitsError(MotionFormatError):
    """Lengths that cannot be right for the declared units (a root 90 m up, bones 30 m long): most likely
    ``units`` says "m" for a motion in centimetres. ``field`` names the offending lengths."""


class RigMapError(TaskInputError):
    """A user rig's joints cannot be matched to the model's skeleton.

    ``unmapped``: the model joints left without a user joint (empty when every joint has one but the map
    is wrong, which ``detail`` then says); ``preset``: the closest rig preset, ``None`` when none came
    near. The message lists both and shows the map format to pass instead.
    """

    MAP_FORMAT = '{"Hips": "<your root joint>", "Spine": "...", ...}'

    def __init__(self, unmapped: list[str], preset: str | None = None, detail: str = ""):
        self.unmapped = list(unmapped)
        self.preset = preset
        parts = [detail] if detail else []
        if self.unmapped:
            parts.append(f"no user joint found for the model's {', '.join(self.unmapped)}")
        parts.append(f"closest preset: {preset!r}" if preset else "no rig preset came close")
        parts.append(f"pass a rig map, a JSON object model joint -> user joint: {self.MAP_FORMAT}")
        super().__init__("; ".join(parts))
