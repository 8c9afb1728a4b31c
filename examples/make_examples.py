"""Write the example files from the bundled model's reconstructions of real takes of the test split.

A reconstruction is the model's own output (its decoder's motion fitted to a take), not the capture, so
no dataset file or cut of one is shipped; the poses still come from real movement, so the example walk
plants its feet. Writes keyframe documents for in-betweening (a walk blocked every 30 frames, and a
partial set) and two 128-frame motions (JSON and BVH) for reconstruction, interpolation and composition.

Run after ``nemf data build`` (the dataset folder holds the test split's takes):
    python examples/make_examples.py [--data cache/bandai] [--iterations 300]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nemf_core.data.dataset import DatasetFolder
from nemf_core.io import save_motion
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.motion import Motion
from nemf_core.tasks.reconstruct import reconstruct

HERE = Path(__file__).parent
WALK = "dataset-1_walk_active_001"
"""The take the walk keyframes come from, and the first example motion."""
OTHER = "dataset-1_walk_musical_001"
"""The second example motion's take."""


def rounded(a) -> list:
    return np.round(np.asarray(a), 5).tolist()


def take(dataset: DatasetFolder, stem: str, frames: int) -> Motion:
    """The first ``frames`` frames of the test-split take whose file name contains ``stem``."""
    for record, motion in dataset.motions("test"):
        if stem in record["name"]:
            return motion.frames(0, frames)
    raise SystemExit(f"no test-split take named like {stem!r} in {dataset.path}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", type=Path, default=Path("cache/bandai"))
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--length", type=int, default=90)
    args = parser.parse_args()
    model = load_checkpoint()
    dataset = DatasetFolder(args.data)
    walk = reconstruct(model, take(dataset, WALK, 128), iterations=args.iterations)
    other = reconstruct(model, take(dataset, OTHER, 128), iterations=args.iterations)
    names = list(walk.skeleton.names)
    base = {
        "fps": model.fps,
        "length": args.length,
        "joints": names,
        "units": "m",
        "rotation_format": "quat_wxyz",
    }
    last = args.length - 1
    full = [
        {
            "frame": f,
            "root_position": rounded(walk.root_positions[f]),
            "rotations": rounded(walk.rotations[f]),
        }
        for f in (0, 30, 60, last)
    ]
    (HERE / "keyframes_walk.json").write_text(json.dumps({**base, "keyframes": full}, indent=1))
    mid = last // 2
    partial = [
        full[0],
        {
            "frame": mid,
            "root_position": rounded(walk.root_positions[mid]),
            "rotations": {
                n: rounded(walk.rotations[mid, names.index(n)]) for n in ("Hips", "UpperLeg_L", "UpperLeg_R")
            },
        },
        {"frame": last, "root_position": rounded(walk.root_positions[last])},
    ]
    (HERE / "keyframes_partial.json").write_text(json.dumps({**base, "keyframes": partial}, indent=1))
    for name, m in (("motion_a", walk), ("motion_b", other)):
        save_motion(m, HERE / f"{name}.json")
        save_motion(m.to_units("cm"), HERE / f"{name}.bvh")
    print("wrote", ", ".join(sorted(p.name for p in HERE.iterdir() if p.suffix in (".json", ".bvh"))))


if __name__ == "__main__":
    main()
