"""The package's version (what checkpoints and ``--version`` name)."""

__version__ = "0.1.0"
