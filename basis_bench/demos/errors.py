"""The errors of :mod:`basis_bench.demos`.

Every error is a :class:`ValueError`, so ``except ValueError`` catches them all; the subclasses
let a caller tell the cases apart. Messages name the dataset (and file, where there is one), say
what is wrong and what would be valid.
"""

from __future__ import annotations

__all__ = [
    "DatasetError",
    "DatasetExistsError",
    "DatasetIntegrityError",
    "DatasetNotFoundError",
    "DatasetStaleError",
    "DatasetTooSmallError",
]


class DatasetError(ValueError):
    """A demonstration dataset cannot be written or loaded as asked (the base class)."""


class DatasetNotFoundError(DatasetError):
    """No dataset of that id under the datasets root; the message lists the ones there are."""


class DatasetExistsError(DatasetError):
    """A dataset of that id already exists and ``force`` was not given."""


class DatasetIntegrityError(DatasetError):
    """A dataset is truncated, corrupted or does not match its recorded checksums."""


class DatasetTooSmallError(DatasetError):
    """A dataset holds fewer transitions or trajectories than were asked for."""


class DatasetStaleError(DatasetError):
    """A dataset was collected by another demonstrator or for another task definition than the
    one asked for (raised by whoever knows the current one: the harness)."""
