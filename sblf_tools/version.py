"""The package version (its own module: util.provenance records it, the package exports it)."""

__version__ = "0.2.0"
