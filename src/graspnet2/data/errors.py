"""The errors raised for malformed scene samples, unreadable shards and unusable datasets."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class DataError(Graspnet2Error, ValueError):
    """Base class of the errors of ``graspnet2.data``.

    Every subclass takes the message as its only positional argument, so that an error raised in
    a DataLoader worker process is re-raised with the same type in the main process (torch
    rebuilds it as ``type(msg)``).
    """


class SampleError(DataError):
    """A scene sample has a wrong shape, dtype or value (see ``graspnet2.data.schema``)."""


class ShardError(DataError):
    """A shard is missing, truncated, corrupt, or holds an undecodable sample.

    Attributes:
        shard: the path of the shard, as a string ("" when unknown).
    """

    def __init__(self, message: str, shard: str = "") -> None:
        super().__init__(message)
        self.shard = shard

    def __reduce__(
        self,
    ) -> tuple[
        type[DataError], tuple[str, str]
    ]:  # keep the shard path through pickling (worker processes)
        return (type(self), (self.args[0], self.shard))


class DatasetError(DataError):
    """A dataset directory is missing, has no shards for a split, or mixes a scene across splits."""


class DataConfigError(DataError):
    """A preprocessing or data-module configuration value is impossible."""
