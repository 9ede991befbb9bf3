"""Option parsing shared by the instance-log commands (export, validate, import) (layer: cli)."""

from __future__ import annotations

from ..errors import InputError

__all__ = ["parse_step_range"]


def parse_step_range(text: str | None) -> tuple[int | None, int | None] | None:
    """``"100:200"`` -> (100, 200), half-open; either side may be empty (``":200"``, ``"100:"``)."""
    if text is None:
        return None
    start_text, sep, stop_text = text.partition(":")
    if not sep:
        raise InputError(f"--steps {text!r}: expected START:STOP (either may be empty), e.g. 100:200")
    try:
        start = int(start_text) if start_text.strip() else None
        stop = int(stop_text) if stop_text.strip() else None
    except ValueError:
        raise InputError(f"--steps {text!r}: START and STOP must be integers") from None
    if start is not None and stop is not None and stop < start:
        raise InputError(f"--steps {text!r}: STOP is before START")
    return start, stop
