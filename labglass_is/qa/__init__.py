"""Rerun recordings for annotation and prediction QA (``labglass qa``).

``build_qa_recording(ds, images_dir, out, ...) -> QAReport`` writes the recording(s);
``read_recording(path)`` / ``verify_recordings(paths)`` read them back with Rerun's own loader.
"""

from .readback import RecordingContents, read_recording, verify_recordings
from .recording import QAReport, build_qa_recording, part_paths, spawn_viewer

__all__ = [
    "QAReport",
    "RecordingContents",
    "build_qa_recording",
    "part_paths",
    "read_recording",
    "spawn_viewer",
    "verify_recordings",
]
