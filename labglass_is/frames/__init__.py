"""Videos -> non-redundant kept frames + ``manifest.jsonl`` (the split groups come from here).

Public API: :func:`extract_frames`, :class:`FrameFilterConfig`, :class:`ExtractionReport`,
:func:`read_manifest`, :class:`ManifestEntry`, :func:`process_video` (one video, no state),
:func:`join_manifest` (the manifest's provenance onto annotated images, by file name).
"""

from __future__ import annotations

from ..lazy import lazy_exports

# Names resolve on first use, so that importing ``labglass_is.frames.config`` (which the command
# line does to build its options) does not load OpenCV.
_EXPORTS = {
    "DROP_REASONS": ".video",
    "MANIFEST_NAME": ".manifest",
    "ExtractionReport": ".extract",
    "FrameFilterConfig": ".config",
    "ManifestEntry": ".manifest",
    "ProvenanceJoin": ".provenance",
    "VideoReport": ".video",
    "assign_video_ids": ".extract",
    "dataset_from_manifest": ".to_dataset",
    "extract_frames": ".extract",
    "join_manifest": ".provenance",
    "process_video": ".video",
    "read_manifest": ".manifest",
    "write_manifest": ".manifest",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS, globals())
