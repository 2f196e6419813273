"""Datasets from flexbench recordings: episode readers, a torch Dataset and exporters."""

from flexbench.datasets.episodes import Episode, McapEpisodes
from flexbench.recording.errors import DatasetError
from flexbench.recording.layout import EpisodeInfo

__all__ = ["DatasetError", "Episode", "EpisodeInfo", "McapEpisodes"]
