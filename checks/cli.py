"""Command-line argument checks shared by every command of the project.

Every command (``python -m studies.quickstart``, ``python -m benchmarks`` and its
``benchmarks.bench_*`` modules, ``scripts/*.py``) keeps one bar:

* every argument is checked before any work starts (an output's directory must be writable, a
  count within its bounds, a list without repeats), and a malformed invocation exits with status
  :data:`EXIT_USAGE` and **one** line on stderr (``PROG: error: ...``; argparse's own
  :meth:`~argparse.ArgumentParser.error` prints the whole usage block first);
* ``--help`` answers without importing torch and the other heavy libraries: a command parses
  first and imports its heavy modules after;
* Ctrl-C exits with status :data:`EXIT_INTERRUPTED` and one line, without a traceback
  (:func:`run_command`).

Like :mod:`checks`, this module uses the standard library only, so that every layer can import it
and importing it costs nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from checks import MAX_SEED, check_int, check_number

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "CommandParser",
    "existing_directory",
    "existing_file",
    "exit_quietly_on_interrupt",
    "integer",
    "number",
    "output_directory",
    "output_file",
    "refuse_repeats",
    "run_command",
    "seed",
]

EXIT_USAGE = 2
"""Exit status of a malformed invocation (argparse's)."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT, as a shell reports it)."""


class CommandParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line: ``PROG: error: ...``."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())}\n")


def exit_quietly_on_interrupt(prog: str) -> None:
    """From now on, an uncaught Ctrl-C is one line on stderr and exit status 130.

    :func:`run_command` covers a command's work; this covers what comes before it in a script
    that parses first and imports its heavy modules at module level afterwards (a Ctrl-C during
    ``import torch`` would print a traceback).
    """
    previous = sys.excepthook

    def hook(kind: type[BaseException], value: BaseException, traceback: Any) -> None:
        if not issubclass(kind, KeyboardInterrupt):
            previous(kind, value, traceback)
            return
        _report_interrupt(prog)
        # Nothing of the command ran yet (it is still importing): no cleanup to wait for.
        os._exit(EXIT_INTERRUPTED)

    sys.excepthook = hook


def run_command(prog: str, work: Callable[[], object]) -> int:
    """Run a command's work after its arguments were checked; Ctrl-C is one line, status 130.

    Returns:
        ``work()``'s status if it is an int, else 0 (a benchmark's ``main`` returns its results),
        or :data:`EXIT_INTERRUPTED` after Ctrl-C.
    """
    try:
        status = work()
    except KeyboardInterrupt:
        _report_interrupt(prog)
        return EXIT_INTERRUPTED
    return status if isinstance(status, int) and not isinstance(status, bool) else 0


def integer(*, minimum: int | None = None, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: a decimal integer in ``[minimum, maximum]``."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        return _checked(check_int, value, minimum=minimum, maximum=maximum)

    parse.__name__ = "integer"  # what argparse names in "invalid <type> value"
    return parse


def number(
    *, minimum: float | None = None, maximum: float | None = None, positive: bool = False
) -> Callable[[str], float]:
    """An argparse ``type``: a finite real number in ``[minimum, maximum]`` (``> 0`` with
    ``positive``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        return _checked(check_number, value, minimum=minimum, maximum=maximum, positive=positive)

    parse.__name__ = "number"
    return parse


def seed(text: str) -> int:
    """An argparse ``type``: a seed, an integer in ``[0, 2**63 - 1]``."""
    return integer(minimum=0, maximum=MAX_SEED)(text)


def output_file(*suffixes: str) -> Callable[[str], Path]:
    """An argparse ``type``: a file the command can write (created with its directories).

    The path must not be a directory, must end in one of ``suffixes`` if any are given, and its
    nearest existing ancestor must be a writable directory: a bad output is found before the
    work, not after it.
    """

    def parse(text: str) -> Path:
        path = Path(text)
        if suffixes and path.suffix not in suffixes:
            raise argparse.ArgumentTypeError(f"{text!r} must end in {' or '.join(suffixes)}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a directory, not a file")
        _check_creatable(text, path.parent)
        return path

    parse.__name__ = "output file"
    return parse


def output_directory(text: str) -> Path:
    """An argparse ``type``: a directory the command can write into (created if missing)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a directory")
    _check_creatable(text, path)
    return path


def existing_directory(text: str) -> Path:
    """An argparse ``type``: a directory that exists."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is not a directory")
    return path


def existing_file(text: str) -> Path:
    """An argparse ``type``: a file that exists."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not a file")
    return path


def refuse_repeats(
    parser: argparse.ArgumentParser, option: str, values: Sequence[Any] | None
) -> None:
    """``parser.error`` if a list option names an entry twice (one line, status 2)."""
    if values is None:
        return
    seen, repeated = set(), []
    for value in values:
        if value in seen and value not in repeated:
            repeated.append(value)
        seen.add(value)
    if repeated:
        parser.error(f"argument {option}: {', '.join(map(repr, repeated))} given more than once")


def _report_interrupt(prog: str) -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe or file
            stream.flush()
    print(f"{prog}: interrupted", file=sys.stderr, flush=True)


def _checked(check: Callable[..., Any], value: Any, **bounds: Any) -> Any:
    try:
        return check("", "value", value, **bounds)
    except (TypeError, ValueError) as err:
        # The checks name an owner and a field ("owner: value must be ..."); argparse names the
        # option itself, so only the requirement is kept.
        raise argparse.ArgumentTypeError(str(err).split(": value ", 1)[-1]) from None


def _check_creatable(text: str, directory: Path) -> None:
    """``directory`` exists as a writable directory or can be created (its nearest existing
    ancestor is one)."""
    ancestor = directory if str(directory) else Path(".")
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: {ancestor} is not writable")
