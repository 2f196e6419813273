"""flexbench: multi-simulator benchmark for FLEX force-space manipulation of articulated objects."""

__version__ = "0.1.0"
