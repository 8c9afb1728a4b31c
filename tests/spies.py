"""Test helpers that watch the library's calls."""

from __future__ import annotations


def counted(monkeypatch, owner, name: str) -> list[int]:
    """Replace ``owner.name`` (a function) by one that counts its calls; returns the count (a list)."""
    calls: list[int] = []
    real = getattr(owner, name)

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, counting)
    return calls
