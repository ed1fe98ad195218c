"""The exception types md3d raises for bad input; CLIs turn each into one line and a non-zero exit."""


class Md3dError(Exception):
    """Base class: a problem the user can fix, reported as one clear line."""


class InputError(Md3dError, ValueError):
    """A malformed or missing input (file, shape, value, click, config entry)."""


class PlanningError(Md3dError):
    """No trajectory can be planned (e.g. an unreachable goal); the message names the stage."""


class PerceptionError(Md3dError):
    """The scene cannot be reconstructed or segmented from the given inputs."""


class CheckpointError(Md3dError):
    """Pretrained weights or a checkpoint are missing or unreadable."""


class DataError(Md3dError):
    """A dataset, shard or episode is missing, corrupt or violates the schema."""


class OutputError(Md3dError):
    """An output location md3d may not write or replace (someone else's files, a file, a read-only place)."""
