"""Test-time optimization (docs/method.md section 4): fit the latents of a frozen model to observations.

The iteration constants (``iterations.py``) and the stop hook of every task (``stopping.py``) load with
the package; the optimizer and its targets, which need torch, load on first use, so that
``nemf_core.optimization.iterations`` imports without torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from nemf_core.optimization.iterations import DEFAULT_ITERATIONS, MAX_ITERATIONS, check_iterations
from nemf_core.optimization.stopping import TaskStopped, stop_point

if TYPE_CHECKING:
    from nemf_core.optimization.engine import OptimizationResult, TTOConfig, optimize_latents
    from nemf_core.optimization.targets import Targets

_LAZY = {
    "OptimizationResult": "engine",
    "TTOConfig": "engine",
    "optimize_latents": "engine",
    "Targets": "targets",
}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)


__all__ = [
    "DEFAULT_ITERATIONS",
    "MAX_ITERATIONS",
    "OptimizationResult",
    "TTOConfig",
    "TaskStopped",
    "Targets",
    "check_iterations",
    "optimize_latents",
    "stop_point",
]
