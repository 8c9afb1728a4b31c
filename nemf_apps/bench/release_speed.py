"""This project's test-time optimization step against the authors' released code, side by side in one run.

The released code (a CPU copy of it, such as ``../shared/reference/nemf-release``) has a step timer,
``tools/time_step.py``, that reads one JSON command a line on stdin and answers one JSON line on stdout:

    {"cmd": "time", "case": "dec" | "full", "B": 1, "warm": 3, "iters": 10} -> {"times": [s, ...], "cpu": [...]}
    {"cmd": "flops", "case": ..., "B": ...} -> {"total": FLOPs, "by_op": {...}}
    {"cmd": "info"} -> {"torch": ..., "field_params": ..., "gmp_params": ..., ...}
    {"cmd": "quit"}

It runs in its own environment (its interpreter, ``--release-python``) as a subprocess: this project never
imports it. Each round times the release's step and this project's (``tto_speed.make_step``: the
``paper`` networks with random weights on a 24-joint SMPL-topology skeleton, identity normalization) on
the same batch sizes and frame count (128), the two sides in alternating order, so that a slow spell of
a shared machine hits both. The ratio release / ours of each round's medians is the figure (> 1: this
project is faster); its median and quartiles over the rounds are reported.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from nemf_core.model.checkpoint import NeMFModel, build_networks
from nemf_core.model.config import PAPER, ModelConfig
from nemf_core.motion.profile import SkeletonProfile
from nemf_core.motion.skeleton import Skeleton

SMPL_NAMES = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
)
"""The 24 SMPL body joints in SMPL's own order (the released code's ``kintree_table``)."""

SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

TIMER = Path("tools") / "time_step.py"


def smpl_skeleton(like: Skeleton | None = None) -> tuple[Skeleton, SkeletonProfile]:
    """A 24-joint skeleton of SMPL's topology and joint order (metres, y up) and its profile (ankles
    and feet as contact joints). Offsets: the stock SMPL rig (``rig.stock``) fitted to ``like``'s bone
    lengths (default: the bundled model's skeleton); they do not change the amount of work."""
    from nemf_core.rig.stock import stock_skeleton

    if like is None:
        from nemf_core.model.checkpoint import load_checkpoint

        like = load_checkpoint(None, parts=("prior",)).skeleton
    stock = stock_skeleton(like, "smpl", units="m", up_axis="y")
    offsets = np.stack([stock.offsets[stock.names.index(n)] for n in SMPL_NAMES])
    skeleton = Skeleton(SMPL_NAMES, SMPL_PARENTS, offsets, units="m", up_axis="y")
    feet = ("left_ankle", "left_foot", "right_ankle", "right_foot")
    return skeleton, SkeletonProfile(feet, (0.08, 0.04, 0.08, 0.04), (0.08, 0.0, 0.08, 0.0))


def paper_model(config: ModelConfig = PAPER, like: Skeleton | None = None) -> NeMFModel:
    """``config``'s networks with random weights (seeded), frozen, on :func:`smpl_skeleton` with identity
    normalization: this project's side of the comparison."""
    skeleton, profile = smpl_skeleton(like)
    torch.manual_seed(0)
    normalizer, prior, gmp = build_networks(config, skeleton, profile, None)
    for m in (prior, gmp):
        m.eval().requires_grad_(False)
    return NeMFModel(config, skeleton, profile, normalizer, prior, gmp, {})


class ReleaseError(RuntimeError):
    """The release's timer failed, answered with an error, or is not where it was looked for."""


class ReleaseTimer:
    """``PY DIR/tools/time_step.py`` as a subprocess (cwd DIR, ``OMP_NUM_THREADS`` and ``NTHREADS`` =
    ``threads``), spoken to in JSON lines. Use as a context manager; its stderr goes to a temporary file
    whose end is quoted when it fails."""

    def __init__(self, directory: str | Path, python: str = "python", threads: int = 1):
        self.directory = Path(directory).resolve()
        script = self.directory / TIMER
        if not script.is_file():
            raise ReleaseError(f"{script}: no step timer there (expected the release's {TIMER})")
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "NTHREADS": str(threads)}
        env.pop("PYTHONPATH", None)  # the release's environment, not this project's
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 -- closed by close()
        try:
            self.process = subprocess.Popen(
                [python, str(script)],
                cwd=self.directory,
                env=env,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
                text=True,
                bufsize=1,
            )
        except OSError as exc:
            raise ReleaseError(f"cannot start {python!r}: {exc}") from exc

    def _stderr_tail(self, chars: int = 2000) -> str:
        self._stderr.seek(0)
        return self._stderr.read()[-chars:]

    def request(self, cmd: dict) -> dict:
        """Send one command, return its answer; raise ReleaseError on an ``error`` answer or a dead timer."""
        try:
            self.process.stdin.write(json.dumps(cmd) + "\n")
            self.process.stdin.flush()
            line = self.process.stdout.readline()
        except (BrokenPipeError, OSError):
            line = ""
        if not line:
            self.process.wait(timeout=10)
            raise ReleaseError(
                f"the release's timer exited ({self.process.returncode}) on {cmd}; its stderr ends:\n"
                + self._stderr_tail()
            )
        answer = json.loads(line)
        if "error" in answer:
            raise ReleaseError(f"the release's timer answered {cmd} with:\n{answer['error']}")
        return answer

    def time(self, case: str, batch: int, warm: int, iters: int) -> list[float]:
        return [
            float(t)
            for t in self.request({"cmd": "time", "case": case, "B": batch, "warm": warm, "iters": iters})[
                "times"
            ]
        ]

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.process.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.process.stdin.close()
                self.process.wait(timeout=30)
            except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
                self.process.kill()
                self.process.wait()
        self._stderr.close()

    def __enter__(self) -> ReleaseTimer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Pairing:
    """The rounds of one (case, batch): each round's median ms per step of the release and of ours."""

    case: str
    batch: int
    release_ms: list[float] = field(default_factory=list)
    ours_ms: list[float] = field(default_factory=list)
    precision: str = "fp32"  # this project's side: float32, or bfloat16 products (``fused.bf16_products``)

    @property
    def ratios(self) -> list[float]:
        """Per round, release ms / ours ms (> 1: this project is faster)."""
        return [a / b for a, b in zip(self.release_ms, self.ours_ms)]

    def ratio_summary(self) -> tuple[float, float, float]:
        """(first quartile, median, third quartile) of the rounds' ratios (inclusive method)."""
        r = self.ratios
        if len(r) == 1:
            return r[0], r[0], r[0]
        q1, q2, q3 = statistics.quantiles(r, n=4, method="inclusive")
        return q1, q2, q3


CASE_NAMES = {"dec": "decoder only", "full": "with the GMP"}


def compare(
    release: ReleaseTimer,
    ours: Callable[[str, int, int, int], list[float]]
    | dict[str, Callable[[str, int, int, int], list[float]]],
    cases: tuple[str, ...] = ("dec", "full"),
    batches: tuple[int, ...] = (1, 16),
    rounds: int = 5,
    warm: int = 3,
    iters: int = 10,
    echo: Callable[[str], None] = print,
) -> list[Pairing]:
    """Alternate the release's step timer and ``ours(case, batch, warm, iters)`` (seconds of each timed
    step) for every (case, batch), ``rounds`` times, printing each round's row as it comes (ms per step:
    the median of that round's ``iters`` steps, after ``warm``) and then, per (case, batch), the median
    ratio release / ours with its quartiles. In even rounds the release goes first, in odd ones ours.
    ``ours`` may be one step timer per precision (``{"fp32": ..., "bf16": ...}``): each gets its own
    rows, all against the same release times of the round."""
    timers = ours if isinstance(ours, dict) else {"fp32": ours}
    pairs = {(c, b, p): Pairing(c, b, precision=p) for c in cases for b in batches for p in timers}
    echo("| round | case | B | ours | release ms | ours ms | release / ours |")
    echo("|---|---|---|---|---|---|---|")
    for r in range(rounds):
        for case in cases:
            for batch in batches:
                sides = [("release", lambda c=case, b=batch: release.time(c, b, warm, iters))]
                sides += [(p, lambda c=case, b=batch, t=t: t(c, b, warm, iters)) for p, t in timers.items()]
                got = {}
                for name, run in sides if r % 2 == 0 else sides[::-1]:
                    got[name] = 1000 * statistics.median(run())
                for p in timers:
                    pair = pairs[case, batch, p]
                    pair.release_ms.append(got["release"])
                    pair.ours_ms.append(got[p])
                    echo(
                        f"| {r + 1} | {CASE_NAMES[case]} | {batch} | {p} | {got['release']:.1f} | {got[p]:.1f} "
                        f"| {got['release'] / got[p]:.2f} |"
                    )
    echo("")
    echo(f"median over {rounds} rounds (ratio > 1: this project is faster)")
    echo("| case | B | ours | release ms | ours ms | release / ours: median | quartiles |")
    echo("|---|---|---|---|---|---|---|")
    for pair in pairs.values():
        q1, q2, q3 = pair.ratio_summary()
        echo(
            f"| {CASE_NAMES[pair.case]} | {pair.batch} | {pair.precision} | {statistics.median(pair.release_ms):.1f} "
            f"| {statistics.median(pair.ours_ms):.1f} | {q2:.2f} | {q1:.2f} - {q3:.2f} |"
        )
    return list(pairs.values())


def flops_table(
    release: ReleaseTimer,
    ours: Callable[[str, int], int],
    cases: tuple[str, ...],
    batches: tuple[int, ...],
    echo: Callable[[str], None] = print,
) -> None:
    """GFLOPs of one step of each side (``FlopCounterMode`` on both: matrix products and convolutions,
    forward and backward)."""
    echo("| case | B | release GFLOP | ours GFLOP | release / ours |")
    echo("|---|---|---|---|---|")
    for case in cases:
        for batch in batches:
            a = float(release.request({"cmd": "flops", "case": case, "B": batch})["total"])
            b = float(ours(case, batch))
            echo(
                f"| {CASE_NAMES[case]} | {batch} | {a / 1e9:.2f} | {b / 1e9:.2f} | {a / b if b else float('nan'):.2f} |"
            )


def run_comparison(
    directory: str | Path,
    python: str = "python",
    batches: tuple[int, ...] = (1, 16),
    rounds: int = 5,
    warm: int = 3,
    iters: int = 10,
    threads: int = 1,
    flops: bool = False,
    model: NeMFModel | None = None,
    echo: Callable[[str], None] = print,
    precisions: tuple[str, ...] | None = None,
) -> list[Pairing]:
    """The whole comparison (module docstring) with this project's ``model`` (default: :func:`paper_model`)
    on ``threads`` torch threads, in each of ``precisions`` (``fp32``; ``bf16``: the fused paths'
    bfloat16 products; None: ``nemf_core.cpu.precisions_available()``, bf16 only where the CPU has
    bfloat16 hardware), printing as it goes: no bf16 step is timed where bf16 is not among them."""
    from nemf_apps.bench.tto_speed import step_flops, step_seconds
    from nemf_core import cpu

    precisions = cpu.precisions_available() if precisions is None else tuple(precisions)
    if not precisions or any(p not in ("fp32", "bf16") for p in precisions):
        raise ValueError(f"precisions are fp32 and/or bf16, got {precisions}")

    torch.set_num_threads(threads)
    model = model if model is not None else paper_model()
    n_field = sum(p.numel() for p in model.prior.field.parameters())
    n_gmp = sum(p.numel() for p in model.gmp.parameters())
    cases = ("dec", "full")
    with ReleaseTimer(directory, python, threads) as release:
        info = release.request({"cmd": "info"})
        echo(
            f"one TTO step (energy, backward, Adam), {model.clip_length} frames, {threads} thread(s) each, "
            f"{model.skeleton.num_joints}-joint SMPL skeleton, random weights; ms per step = median of "
            f"{iters} steps after {warm}"
        )
        echo(
            f"release: torch {info.get('torch')}, field {info.get('field_params', 0) / 1e6:.2f} M, "
            f"GMP {info.get('gmp_params', 0) / 1e6:.2f} M (its count: every non-scalar GMP tensor, its dense "
            f"masks and pooling matrices included) | ours: torch {torch.__version__}, field "
            f"{n_field / 1e6:.2f} M, GMP {n_gmp / 1e6:.2f} M parameters"
        )
        echo("")
        timers = {
            p: (lambda c, b, w, i, p=p: step_seconds(model, c, b, w, i, bf16=p == "bf16")) for p in precisions
        }
        pairs = compare(
            release,
            timers,
            cases,
            batches,
            rounds,
            warm,
            iters,
            echo,
        )
        if flops:
            echo("")
            flops_table(release, lambda c, b: step_flops(model, c, b), cases, batches, echo)
    return pairs


__all__ = [
    "SMPL_NAMES",
    "SMPL_PARENTS",
    "Pairing",
    "ReleaseError",
    "ReleaseTimer",
    "compare",
    "flops_table",
    "paper_model",
    "run_comparison",
    "smpl_skeleton",
]
