"""Datasets from flexbench recordings: episode readers, a torch Dataset and exporters."""

from flexbench.datasets.episodes import Episode, EpisodeInfo, McapEpisodes
from flexbench.recording.errors import DatasetError

__all__ = ["DatasetError", "Episode", "EpisodeInfo", "McapEpisodes"]
