"""Errors the tool reports to its users.

Every error a user can cause (a bad path, a damaged log, a wrong option) is a
:class:`ForensicsError`. Each subclass builds its own one-line message, so the
CLI prints ``error: <message>`` and exits with code 2 without a traceback.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


class ForensicsError(Exception):
    """Base of every error caused by the input or the options, not by a bug."""

    exit_code = 2


class LogOpenError(ForensicsError):
    """A log cannot be opened or holds no readable message."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class TopicSelectionError(ForensicsError):
    """No topic, or more than one candidate topic, fits a role (camera or steering)."""

    def __init__(self, path: Path | str, role: str, candidates: Sequence[str], option: str) -> None:
        self.path = Path(path)
        self.role = role
        self.candidates = list(candidates)
        if not self.candidates:
            message = f"{self.path}: no {role} topic found"
        else:
            listed = ", ".join(self.candidates)
            message = f"{self.path}: several {role} topics ({listed}); choose one with {option}"
        super().__init__(message)


class UnknownTopicError(ForensicsError):
    """A topic named on the command line is not in the log."""

    def __init__(self, path: Path | str, topic: str, available: Sequence[str]) -> None:
        self.path = Path(path)
        self.topic = topic
        listed = ", ".join(available) or "none"
        super().__init__(f"{self.path}: topic {topic!r} is not in the log (topics: {listed})")


class FieldPathError(ForensicsError):
    """A dotted field path does not exist in a message type."""

    def __init__(self, path: Path | str, field: str, msgtype: str, fields: Sequence[str]) -> None:
        self.path = Path(path)
        self.field = field
        self.msgtype = msgtype
        listed = ", ".join(fields) or "none"
        super().__init__(
            f"{self.path}: field {field!r} does not exist in {msgtype} (fields here: {listed})"
        )


class DecodeError(ForensicsError):
    """A message cannot be decoded as the image or steering value it should hold."""

    def __init__(self, path: Path | str, topic: str, problem: str) -> None:
        self.path = Path(path)
        self.topic = topic
        super().__init__(f"{self.path}: topic {topic}: {problem}")


class UsageError(ForensicsError):
    """An option value is invalid."""


def describe_exception(err: BaseException) -> str:
    """``Type: first line of the message``, for errors raised inside the log libraries."""
    lines = str(err).strip().splitlines()
    if lines:
        return f"{type(err).__name__}: {lines[0]}"
    if isinstance(err, AssertionError):  # a library's internal check on a damaged record
        return "a record that does not hold together (AssertionError)"
    return type(err).__name__
