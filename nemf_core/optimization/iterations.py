"""How many test-time optimization iterations: the default, the limit, and one rule for a task's call.

This module imports neither torch nor numpy, so the command line can read the constants for its option
defaults without slowing ``nemf --help``.
"""

from __future__ import annotations

DEFAULT_ITERATIONS = 600
"""Adam steps of a test-time optimization unless a caller says otherwise (the paper's schedule: learning
rate 0.1, decayed to 0.07 and 0.049 at one and two thirds)."""

MAX_ITERATIONS = 2000
"""The most iterations the applications accept by default: the command line enforces it, and the
service's ``NEMF_MAX_ITERATIONS`` defaults to it. 2000 is 3.3 times the default, past which the energy
barely moves; at the bundled model's 0.023 s per iteration (128 frames, one clip, one core;
docs/results/speed.md#the-fused-paths) it is about 45 s per clip, where 1e8 iterations would run for
weeks. The library functions themselves take any count."""


def check_iterations(iterations: int, limit: int = MAX_ITERATIONS) -> int:
    """``iterations`` if it is in ``[0, limit]``; otherwise ValueError naming the value and the limit."""
    if iterations < 0:
        raise ValueError(f"iterations: {iterations} is negative; use 0 (the encoder alone) or more")
    if iterations > limit:
        raise ValueError(f"iterations: {iterations} is more than the limit of {limit}")
    return iterations


__all__ = ["DEFAULT_ITERATIONS", "MAX_ITERATIONS", "check_iterations"]
