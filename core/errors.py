"""The errors a user can cause, each with a message that names the culprit."""

from __future__ import annotations


class VolRayError(Exception):
    """Base of every error VolRay raises on purpose."""


class VolumeFormatError(VolRayError, ValueError):
    """A volume file or array cannot be read: names the file and what is wrong."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class SettingsError(VolRayError, ValueError):
    """A render setting, transfer function or camera is out of range or malformed."""


class GpuError(VolRayError):
    """The GPU cannot hold or draw what was asked (out of memory, a size limit, a GL error):
    names the size and the limit."""


class VolRayWarning(UserWarning):
    """Something was lost on the way but a result was made (a reduced level of detail, a table
    too coarse for a feature); the CLI prints it as one line."""
