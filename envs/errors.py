"""The one error that the loaders of ``envs`` raise for a file they cannot read.

:func:`envs.episodes.load_episodes`, :func:`envs.demonstrations.load_episodes_parquet` and
:func:`envs.experts.load_expert` turn every kind of damage (a missing, truncated, empty or foreign
file, wrong keys, wrong dtypes or shapes, sizes that the file cannot hold) into a
:class:`LoadError` whose message names the loader, the file and what is wrong, in the style of
:func:`models.io.load_policy` (``envs`` cannot import ``models``, so the type is defined here).
It subclasses ``ValueError``, so code that catches ``ValueError`` keeps working.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["LoadError"]


class LoadError(ValueError):
    """A file that an ``envs`` loader cannot read as what it should hold.

    The message reads ``"<loader>: <path> <problem>"``.

    Attributes:
        loader: the function that refused the file.
        path: the file.
        problem: what is wrong with it.
    """

    def __init__(self, loader: str, path: str | os.PathLike, problem: str) -> None:
        self.loader, self.path, self.problem = loader, Path(path), problem
        super().__init__(f"{loader}: {self.path} {problem}")

    def __reduce__(self) -> tuple[type, tuple[str, Path, str]]:
        # Rebuilt from its parts when it crosses a process boundary (a worker's error).
        return type(self), (self.loader, self.path, self.problem)
