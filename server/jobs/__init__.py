"""Background jobs: a runner in the server process spawns one worker process per running job."""

from .runner import JobRunner

__all__ = ["JobRunner"]
