"""Episode files (format v1): the dataclasses, a validating streaming reader and an atomic writer."""

from .format import Episode, EpisodeFormatError, Push
from .reader import EpisodeReader, validate_file
from .writer import EpisodeWriter, write_episodes

__all__ = ["Episode", "EpisodeFormatError", "EpisodeReader", "EpisodeWriter", "Push",
           "validate_file", "write_episodes"]
