"""Errors of the tracking stage (each message says what to do)."""

from __future__ import annotations

try:
    from ..errors import MagicMirrorError as _Base
except ImportError:  # the project-wide base error is optional for this stage
    _Base = RuntimeError


class TrackError(_Base):
    """Tracking cannot go on; the message names the input and what to do."""


class TrackCancelled(TrackError):
    """The caller cancelled; the frames finished so far are kept."""
