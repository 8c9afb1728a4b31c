"""Write ``keyframes_cmu_120fps.json``: keyframes on a CMU-style 31-joint rig at 120 fps, in centimetres.

The poses are the example walk (``motion_a.json``, the bundled model's reconstruction of a test take)
rendered at 120 fps and retargeted to the stock CMU-style rig (``nemf_core.rig.stock``): LHipJoint,
LowerBack, Neck1, finger and thumb joints included. The document carries its rig in a ``skeleton`` block,
as a capture exported from another tool would: 40 context frames (10 at 30 fps) and a target frame
120 frames (one second) after the last of them, the LAFAN1 pattern with a 30-frame gap.

    python examples/make_rig_example.py
"""

from __future__ import annotations

import json
from pathlib import Path

from nemf_core.io import json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import resample
from nemf_core.rig.stock import stock_skeleton
from nemf_core.tasks.rigs import binding

HERE = Path(__file__).parent
CONTEXT = 40  # frames at 120 fps: 10 at 30 fps
GAP = 120  # frames at 120 fps: 30 at 30 fps


def main() -> None:
    model = load_checkpoint()
    walk = json_motion.load(HERE / "motion_a.json").to_units("m")
    cmu = stock_skeleton(model.skeleton, "cmu", units="cm")
    length = CONTEXT + GAP + 1
    at_120 = resample(walk, 120.0).frames(0, length)
    on_rig = binding(model, cmu).from_model(at_120)
    frames = [*range(CONTEXT), length - 1]
    keys = keyframes_io.document_of(on_rig, frames)
    out = HERE / "keyframes_cmu_120fps.json"
    out.write_text(json.dumps(keys) + "\n", encoding="utf-8")
    print(f"{out}: {len(frames)} keyframes on {len(keys['joints'])} joints, {length} frames at 120 fps")


if __name__ == "__main__":
    main()
