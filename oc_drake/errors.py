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


class InvalidPolicyError(OcDrakeError, ValueError):
    """A policy file is not one the policy executor runs (`oc_drake.policy.onnx_policy.load_policy`).

    Attributes:
        reason: what is wrong; for a mismatch, the expected and the found value.
        field: the offending metadata field or graph port (``metadata.control_period_s``, ``input``), or
            ``None`` when the file as a whole is not a policy.
        path: the file, or ``None`` for metadata checked on its own.
    """

    def __init__(self, reason: str, *, field: str | None = None, path: str | None = None) -> None:
        self.reason = reason
        self.field = field
        self.path = path
        parts = ([repr(path)] if path is not None else []) + ([field] if field is not None else []) + [reason]
        super().__init__(": ".join(parts))
