"""The project's exception hierarchy.

Every error a user can cause is one of these; each message names the offending
field (or JSON path) and the value, so a command line can print it on one line.
"""

from __future__ import annotations


class OcDrakeError(Exception):
    """Base class of every error raised on purpose by oc_drake."""


class InvalidSceneError(OcDrakeError, ValueError):
    """A scene description (YAML or `SceneSpec`) is malformed.

    Attributes:
        field: dotted path of the offending field, e.g. ``objects[1].size``.
        reason: what is wrong with its value.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class PlanningError(OcDrakeError):
    """CF-Gen could not produce a plan that meets its targets."""


class InvalidTaskError(OcDrakeError, ValueError):
    """A task or a plan JSON is malformed; the message carries the JSON path."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class InvalidReferenceError(OcDrakeError, ValueError):
    """A reference was asked for something it cannot give (a bad cut, a mismatched concatenation)."""


class UsageError(OcDrakeError, ValueError):
    """A command-line flag (or the argument of `oc_drake.run.run_task` it feeds) is wrong or misplaced.

    Attributes:
        flag: the offending flag, e.g. ``--disturb``.
        reason: what is wrong with it.
    """

    def __init__(self, flag: str, reason: str) -> None:
        self.flag = flag
        self.reason = reason
        super().__init__(f"{flag}: {reason}")
