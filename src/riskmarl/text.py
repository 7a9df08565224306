"""Text for the user: one line, safe for a terminal, in readable units.

The helpers every message of riskmarl uses to quote a value it did not write itself (a file name,
a field read from a file, a flag) and to give a size in memory. No riskmarl import: every layer
may use them.
"""

from __future__ import annotations

#: Longest text of a value a message or the card quotes from a file; longer ones are cut.
TEXT_LIMIT = 200


def printable(value: object, limit: int = TEXT_LIMIT) -> str:
    """``value`` as one line of text safe for a terminal: control and other non-printable
    characters (escape codes, bidi overrides, newlines) escaped as ``\\x1b``, ``\\u202e``, ...,
    and text longer than ``limit`` cut, with a note of the full length."""
    text = value if isinstance(value, str) else str(value)
    full = len(text)
    if full > limit:
        text = text[:limit]
    if not text.isprintable():
        text = "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in text)
    return text if full <= limit else f"{text}... [cut, {full} characters in all]"


def memory_text(n_bytes: float) -> str:
    """``n_bytes`` in readable units (``"1.5 GiB"``)."""
    value = float(n_bytes)
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if value < 1024 or unit == "PiB":
            return f"{value:.0f} {unit}" if unit == "bytes" else f"{value:.3g} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


__all__ = ["TEXT_LIMIT", "memory_text", "printable"]
