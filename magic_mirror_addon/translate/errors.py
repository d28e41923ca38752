"""Errors of the translator stage (subclasses of the engine's base error)."""

from __future__ import annotations

try:
    from ..errors import MagicMirrorError
except ImportError:  # the shared base error not present in this checkout
    class MagicMirrorError(RuntimeError):
        """Base error whose message says what to do."""


class TranslatorError(MagicMirrorError):
    """The translator file is missing or malformed, or its input has the wrong shape."""


class TranslatorDataError(MagicMirrorError):
    """Training data missing or malformed; the message says what to do."""
