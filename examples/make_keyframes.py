"""Write the example keyframe files from a motion sampled from the bundled model (our own output; no
dataset file is used). Run: python examples/make_keyframes.py [--seed S]"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nemf_core.checkpoint import load_checkpoint
from nemf_core.synthesis import sample_motions

HERE = Path(__file__).parent


def rounded(a) -> list:
    return np.round(np.asarray(a), 5).tolist()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--length", type=int, default=90)
    args = parser.parse_args()
    model = load_checkpoint()
    motion = sample_motions(model, 1, seed=args.seed)[0]
    names = list(model.skeleton.names)
    base = {"fps": model.fps, "length": args.length, "joints": names, "units": "m", "rotation_format": "quat_wxyz"}
    last = args.length - 1
    full = [{"frame": f, "root_position": rounded(motion.root_positions[f]), "rotations": rounded(motion.rotations[f])}
            for f in (0, last // 3, 2 * last // 3, last)]
    (HERE / "keyframes_walk.json").write_text(json.dumps({**base, "keyframes": full}, indent=1))
    partial = [
        full[0],
        {"frame": last // 2, "rotations": {n: rounded(motion.rotations[last // 2, names.index(n)]) for n in ("Hips", "UpperLeg_L", "UpperLeg_R")}},
        {"frame": last, "root_position": rounded(motion.root_positions[last])},
    ]
    (HERE / "keyframes_partial.json").write_text(json.dumps({**base, "keyframes": partial}, indent=1))
    print("wrote", HERE / "keyframes_walk.json", "and", HERE / "keyframes_partial.json")


if __name__ == "__main__":
    main()
