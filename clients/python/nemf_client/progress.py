"""Showing a job's progress while ``wait`` follows it: a tqdm bar of iterations (when tqdm is installed,
``pip install "nemf-client[progress]"``; without it, nothing is shown), a function of your own, or both
off.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from nemf_client.models import ProgressEvent

ProgressCallback = Callable[[ProgressEvent], Any]
ProgressArg = bool | ProgressCallback | None
"""What ``wait(progress=...)`` takes: True (a tqdm bar, if tqdm is installed), False/None (nothing), or a
function called with each ``ProgressEvent``."""


def tqdm_class():
    """tqdm's bar class, or None when tqdm is not installed."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm


class Reporter:
    """Passes each progress event of one job on: to ``progress`` when it is a function, else to a tqdm
    bar (``progress=True``) opened at the first event with a total, its position the iteration."""

    def __init__(self, progress: ProgressArg, description: str = "") -> None:
        self.callback = progress if callable(progress) else None
        self.bar_class = tqdm_class() if progress is True else None
        self.description, self.bar, self.last = description, None, None

    def update(self, event: ProgressEvent) -> None:
        """Report ``event`` unless it repeats the last one."""
        if event == self.last:
            return
        self.last = event
        if self.callback is not None:
            self.callback(event)
        if self.bar_class is not None and event.total > 0:
            self._draw(event)

    def _draw(self, event: ProgressEvent) -> None:
        if self.bar is None:
            self.bar = self.bar_class(total=event.total, desc=self.description, unit="it", leave=True)
        if self.bar.total != event.total:
            self.bar.reset(total=event.total)
        if event.loss is not None:
            self.bar.set_postfix(loss=f"{event.loss:.4g}", refresh=False)
        self.bar.update(event.iteration - self.bar.n)  # by the step, so that tqdm's rate is right

    def close(self) -> None:
        """Close the bar (if one was opened)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
