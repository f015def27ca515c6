"""The one error type of recordings/: a file that cannot be read or written, in one clear line."""

from __future__ import annotations


class RecordingError(Exception):
    """A recording is missing, not MCAP, truncated (without recover) or could not be written."""
