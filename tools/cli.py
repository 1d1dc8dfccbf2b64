"""What every command's command line shares: its parser, its options, its grammars, its errors.

Every tool builds its parser with :class:`ToolParser`, so all of them

- show the command users type in ``--help`` and in errors (``python -m tools.bench_planner``,
  from :data:`tools.COMMANDS`, not the file name ``planner.py``; :func:`command_name`);
- take their description from the module docstring's first line, as plain text
  (:func:`summary_line`: reStructuredText roles and literals stripped);
- spell the common options one way (:meth:`ToolParser.add_seeds`, :meth:`~ToolParser.add_workers`
  with ``--dask``, :meth:`~ToolParser.add_out`, :meth:`~ToolParser.add_overrides` for
  ``--set KEY=VALUE``, :meth:`~ToolParser.add_max_evals`, :meth:`~ToolParser.add_progress`),
  checked while parsing, so a bad value is refused before anything runs;
- report an error found after parsing the same way argparse reports a bad option
  (:meth:`ToolParser.fail`: ``PROG: error: MESSAGE`` on standard error, exit status 2).

The grammars are plain functions, one each: :func:`parse_seeds` (``0-9``, ``0,3,5``,
``0-2,7``), :func:`parse_times` and :func:`parse_floats` (comma lists of numbers),
:func:`comma_list` (names), :func:`parse_set_args` (``KEY=VALUE`` pairs, the ground station's own
grammar from :mod:`gcs_planner.planning.config_overrides`, a module that imports nothing else).
Light on purpose: nothing here imports the simulator, the ground station's machinery or the
closed loop, or starts anything.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any, NoReturn, TypeVar

from gcs_planner.planning.config_overrides import parse_set_args

__all__ = [
    "ToolParser",
    "arg_type",
    "comma_list",
    "command_name",
    "overrides_of",
    "parse_floats",
    "parse_seeds",
    "parse_set_args",
    "parse_times",
    "plain",
    "positive_int",
    "run",
    "setup_logging",
    "summary_line",
]

_T = TypeVar("_T")
_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain(text: str) -> str:
    """``x`` -> x, :func:`a.b` -> a.b, *x* -> x: what a terminal should show."""
    text = _ROLE.sub(r"\1", text)
    text = text.replace("``", "")
    return re.sub(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])", r"\1", text)


def summary_line(doc: str | None) -> str:
    """The first line of a module docstring, as plain text."""
    return plain((doc or "").strip().splitlines()[0]) if doc and doc.strip() else ""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"0-2,7"`` -> sorted unique non-negative ints.

    Raises:
        ValueError: naming the list, for anything else (``5-2``, ``-1``, ``1.5``, an empty list).
    """
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        a, sep, b = part.partition("-")
        try:
            if sep:
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                seeds.update(range(lo, hi + 1))
            else:
                seeds.add(int(part))
        except ValueError:
            raise ValueError(f"bad seed list {text!r}: use e.g. 0-9 or 0,3,5") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"bad seed list {text!r}: need non-negative seeds")
    return sorted(seeds)


def parse_floats(text: str, what: str = "number") -> tuple[float, ...]:
    """``"0,0.1,0.3"`` -> (0.0, 0.1, 0.3); blanks between commas are skipped.

    Raises:
        ValueError: ``bad <what> list ...`` for an entry that is not a number.
    """
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"bad {what} list {text!r}: use e.g. 10,20,30") from None


def parse_times(text: str) -> tuple[float, ...]:
    """``"10,20.5"`` -> (10.0, 20.5): a comma list of times, s; raises ValueError on a bad number."""
    return parse_floats(text, "time")


def comma_list(values: str | Iterable[str]) -> list[str]:
    """Names from comma lists (one string or several, e.g. a repeated option), stripped, first-seen order, no repeats."""
    items = [values] if isinstance(values, str) else values
    out: list[str] = []
    for v in items:
        out.extend(x.strip() for x in v.split(",") if x.strip())
    return list(dict.fromkeys(out))


def positive_int(text: str) -> int:
    """An integer >= 1 (worker counts, budgets)."""
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise ValueError(f"must be >= 1, got {value}")
    return value


def arg_type(parse: Callable[[str], _T]) -> Callable[[str], _T]:
    """``parse`` as an argparse ``type``: its ValueError's message becomes the option's error.

    (argparse shows a plain ValueError from a ``type`` as "invalid <function name> value"; an
    ArgumentTypeError is shown as its own message.)
    """

    def convert(text: str) -> _T:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = parse.__name__
    return convert


def _set_pair(text: str) -> tuple[str, str]:
    return parse_set_args([text])[0]


def command_name(module: str) -> str:
    """The command users type for a tool module: ``python -m tools.NAME``.

    A module listed in :data:`tools.COMMANDS` is named by its documented name
    (``tools.bench.planner`` -> ``python -m tools.bench_planner``); ``"__main__"`` is resolved
    to the module ``python -m`` runs.
    """
    from tools import COMMANDS

    if module == "__main__":
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        module = spec.name if spec is not None else module
    by_target = {target: name for name, target in COMMANDS.items()}
    return f"python -m {by_target.get(module, module)}"


class ToolParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` for a tool: its command name, its docstring, the shared options.

    Args:
        module: the tool's ``__name__`` (its command name follows, :func:`command_name`).
        doc: the tool's module docstring (its first line is the description).
        **kwargs: passed to :class:`argparse.ArgumentParser`.
    """

    def __init__(self, module: str, doc: str | None, **kwargs: Any) -> None:
        kwargs.setdefault("prog", command_name(module))
        kwargs.setdefault("description", summary_line(doc))
        super().__init__(**kwargs)

    def add_seeds(self, default: str, help: str | None = None) -> None:
        """``--seeds LIST`` (:func:`parse_seeds`; ``args.seeds`` is a sorted list of ints)."""
        self.add_argument("--seeds", type=arg_type(parse_seeds), default=default, metavar="LIST",
                          help=help or f"run seeds, e.g. 0-9 or 0,3,5 (default {default})")

    def add_workers(self, default: int = 1, *, dask: bool = False,
                    help: str = "local worker processes") -> None:
        """``--workers N`` (>= 1), with ``--dask ADDRESS`` as the alternative when ``dask``."""
        target: argparse.ArgumentParser | argparse._MutuallyExclusiveGroup = self
        if dask:
            target = self.add_mutually_exclusive_group()
        target.add_argument("--workers", type=arg_type(positive_int), default=default, metavar="N",
                            help=f"{help} (default {default})")
        if dask:
            target.add_argument("--dask", metavar="ADDRESS", default=None,
                                help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (needs the "
                                     "'tools' extra and, on every worker, this repository)")

    def add_out(self, help: str = "output directory", default: str | None = None) -> None:
        """``--out DIR`` (required unless a default is given)."""
        self.add_argument("--out", required=default is None, default=default, metavar="DIR",
                          help=help if default is None else f"{help} (default {default})")

    def add_overrides(self, help: str = "planner config override, e.g. cro.c1=0.3 (repeatable)") -> None:
        """``--set KEY=VALUE`` (repeatable; ``args.overrides`` is a list of ``(key, value)``)."""
        self.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                          type=arg_type(_set_pair), help=help)

    def add_max_evals(self, help: str = "cost evaluations per decision, every optimizer "
                                        "(the config key max_evals)") -> None:
        """``--max-evals N`` (>= 1): shorthand for ``--set max_evals=N`` (:func:`overrides_of`)."""
        self.add_argument("--max-evals", type=arg_type(positive_int), default=None, metavar="N", help=help)

    def add_progress(self) -> None:
        """``--no-progress``: no progress bar (a progress bar needs the 'tools' extra's tqdm)."""
        self.add_argument("--no-progress", action="store_true", help="no progress bar")

    def fail(self, message: str, status: int = 2) -> int:
        """Report an error found after parsing as argparse reports a bad option; returns ``status``."""
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        return status

    def command_line(self, argv: Sequence[str] | None) -> str:
        """The invocation as users would type it: the command name and its arguments."""
        args = list(sys.argv[1:] if argv is None else argv)
        return " ".join([self.prog, *args])


def overrides_of(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """The planner overrides of ``--set`` and ``--max-evals`` (the latter last, so it wins)."""
    out: list[tuple[str, Any]] = list(getattr(args, "overrides", []))
    if getattr(args, "max_evals", None) is not None:
        out.append(("max_evals", args.max_evals))
    return out


def run(main: Callable[[], int | None]) -> NoReturn:
    """Run a tool's ``main`` as the program, from the tool's ``if __name__ == "__main__":`` block.

    Its return value is the exit status; a missing optional package
    (:class:`tools.extras.MissingExtraError`) is one error line saying what to install, exit 1.
    """
    from tools.extras import MissingExtraError

    try:
        status = main()
    except MissingExtraError as exc:
        print(f"{command_name('__main__')}: error: {exc}", file=sys.stderr)
        status = 1
    raise SystemExit(status)


def setup_logging() -> None:
    """Warnings and errors of cotrack's loggers on standard error, ``LEVEL name: message``."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
