"""Stopping a task on request at any stage: the caller's ``should_stop()``, polled through the task.

A task takes one ``should_stop`` callable (a cancel flag, a deadline: whatever its caller checks) and
passes that one object down. The optimization checks it before every iteration and, stopped, returns
the latents reached so far (``OptimizationResult.cancelled``); a task then has no result to give, so it
raises :class:`TaskStopped`. The stages after the optimization (decoding windows at a high rate,
restoring keys, retargeting to the user's rig, resampling, building a result document) call
:func:`stop_point` between their steps, or loop over :func:`checked`, or hand a lower room's loop a
:func:`stepper` (retargeting joint by joint), so a stop is honoured within one step of any stage rather
than at the end of the task.

This module imports nothing from the rest of the library (nor torch), so any room above it may use it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from functools import partial
from typing import TypeVar

ShouldStop = Callable[[], bool]
"""True once the task is to stop; called often (between steps), so it should be cheap."""

T = TypeVar("T")


class TaskStopped(Exception):
    """A task ended early because its ``should_stop()`` said so: there is no result. Not a ``ValueError``:
    nothing was wrong with the input. ``stage`` names the stage it stopped in."""

    def __init__(self, stage: str):
        self.stage = stage
        super().__init__(f"stopped on request during {stage}")


def stop_point(should_stop: ShouldStop | None, stage: str) -> None:
    """Raise :class:`TaskStopped` (naming ``stage``) where ``should_stop`` is given and says stop."""
    if should_stop is not None and should_stop():
        raise TaskStopped(stage)


def checked(items: Iterable[T], should_stop: ShouldStop | None, stage: str) -> Iterator[T]:
    """``items`` one by one, with a :func:`stop_point` before each."""
    for item in items:
        stop_point(should_stop, stage)
        yield item


def stepper(should_stop: ShouldStop | None, stage: str) -> Callable[[], None] | None:
    """A :func:`stop_point` for ``stage`` as a function of no arguments, for a lower room's loop that
    takes a step hook and knows nothing of stopping (``rig.retarget.Step``); None without ``should_stop``."""
    return None if should_stop is None else partial(stop_point, should_stop, stage)


def stop_if_cancelled(cancelled: bool, stage: str = "optimization") -> None:
    """Raise :class:`TaskStopped` where an optimization came back ``cancelled`` (it stopped on request)."""
    if cancelled:
        raise TaskStopped(stage)


__all__ = ["ShouldStop", "TaskStopped", "checked", "stepper", "stop_if_cancelled", "stop_point"]
