"""Comma-separated option values (``--formulations dense,sparse``), shared by the commands (layer: cli)."""

from __future__ import annotations

from ..errors import InputError

__all__ = ["comma_names"]


def comma_names(text: str, option: str) -> tuple[str, ...]:
    """The names of ``text`` split at commas, stripped, duplicates removed in order; :class:`InputError`
    naming ``option`` when there is none."""
    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    if not names:
        raise InputError(f"{option}: nothing given")
    return names
