"""What the three programs' ``main`` functions share: one tail for bad input.

``run_main`` parses the arguments and calls the handler that the chosen parser set with
``set_defaults(func=…)``; a :class:`RangecoverError` (bad input, said in one line) is
printed as ``PROG: error: …`` (``error: …`` with no PROG) and gives exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from shared.errors import RangecoverError
from shared.exits import EXIT_BAD_INPUT

Handler = Callable[[argparse.Namespace], int]


def run_main(prog: str, parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv``, run ``args.func(args)``; RangecoverError -> one line, exit 2."""
    args = parser.parse_args(argv)
    func: Handler = args.func
    try:
        return func(args)
    except RangecoverError as exc:
        print(f"{prog}: error: {exc}" if prog else f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
