"""The engine's errors: one base class, so the Blender operators and the command line catch one thing.

Every error the engine raises for bad input, a missing or corrupt file, or a cancelled run is a
``MagicMirrorError`` whose message names what went wrong and says what to do; anything else that
escapes is a bug. The stages' own errors subclass it (``TrackError`` in track/, ...).
"""

from __future__ import annotations


class MagicMirrorError(Exception):
    """Base of the engine's errors; ``str(error)`` is the message for the user (what to do)."""


class Cancelled(MagicMirrorError):
    """The run was cancelled by its caller (``should_cancel()`` turned True); nothing was written."""


class ModelFileError(MagicMirrorError, RuntimeError):
    """A model file is missing or corrupt; the message says how to fix it."""


class HeadModelError(MagicMirrorError, RuntimeError):
    """The head model file is missing or malformed; the message says how to fix it."""


class MediaError(MagicMirrorError, ValueError):
    """A file cannot be read as a picture or a video; the message names it and says what to do."""


class EnrollmentError(MagicMirrorError, RuntimeError):
    """Enrollment cannot go on; the message names the input and what to do."""


class EnrollmentCancelled(EnrollmentError, Cancelled):
    """Enrollment was cancelled (``should_cancel`` returned True); nothing was written."""


__all__ = ["MagicMirrorError", "Cancelled", "ModelFileError", "HeadModelError", "MediaError", "EnrollmentError",
           "EnrollmentCancelled"]
