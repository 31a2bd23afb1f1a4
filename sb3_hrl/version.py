"""The package version, in a module of its own so that the models can record it without importing the package."""

__version__ = "0.2.0"
