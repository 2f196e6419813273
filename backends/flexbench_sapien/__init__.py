"""flexbench sapien backend (work in progress)."""
