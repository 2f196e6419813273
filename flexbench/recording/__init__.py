"""MCAP recording of force-space episodes: writer, bounded reader, recovery (see DESIGN.md section 6)."""

from flexbench.recording.errors import DatasetError
from flexbench.recording.recorder import EpisodeMeta, McapRecorder

__all__ = ["DatasetError", "EpisodeMeta", "McapRecorder"]
