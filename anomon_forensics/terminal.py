"""Text bound for a terminal, made harmless: names from a log (topics, paths) may hold
control characters that would move the cursor, recolour or clear the screen."""

from __future__ import annotations

import unicodedata


def printable(text: str) -> str:
    """``text`` with every control character (other than a newline or tab) escaped as
    ``\\xNN`` / ``\\uNNNN``, so a topic named with escape codes prints as its bytes."""
    if text.isprintable():
        return text
    return "".join(
        ch if ch in "\n\t" or unicodedata.category(ch)[0] != "C" else _escape(ch) for ch in text
    )


def _escape(ch: str) -> str:
    code = ord(ch)
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"
