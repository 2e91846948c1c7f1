"""Session recording: one crash-safe HDF5 file per session (docs/recording-format.md)."""

from hil.errors import RecordingError
from hil.recording.format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SUPPORTED_VERSIONS,
    TARGET_DTYPE,
    TARGET_FIELDS,
    FrameStatus,
)
from hil.recording.provenance import git_revision, provenance
from hil.recording.reader import IQFrames, RecordedSchedule, Recording, open_recording
from hil.recording.recover import needs_recovery, recover_recording
from hil.recording.summary import summarize
from hil.recording.writer import RecordingWriter

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SUPPORTED_VERSIONS",
    "TARGET_DTYPE",
    "TARGET_FIELDS",
    "FrameStatus",
    "IQFrames",
    "RecordedSchedule",
    "Recording",
    "RecordingError",
    "RecordingWriter",
    "git_revision",
    "needs_recovery",
    "open_recording",
    "provenance",
    "recover_recording",
    "summarize",
]
