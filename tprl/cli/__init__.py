"""The ``tprl`` command line: thin wrappers over the library.

One module per command group; this package is the only place that parses
arguments, and nothing in the library imports it:

- :mod:`tprl.cli.face`: ``geodesics-check``, ``preprocess``, ``landmarks``, ``describe``, ``compare``;
- :mod:`tprl.cli.population`: ``study``, ``benchmark``, ``fit-weights``, ``ablate``;
- :mod:`tprl.cli.robustness`: ``robustness``;
- :mod:`tprl.cli.data`: ``data synth``, ``data info``;
- :mod:`tprl.cli.cache`: ``cache info``, ``cache verify``, ``cache clear``;
- :mod:`tprl.cli.options`: the options several commands share.

Every command turns bad input (a :class:`~tprl.errors.TprlError`, or a file
the system cannot open or write) into one line on stderr, ``tprl: error: ...``,
and exit status 2; it never leaves a half-written output file.  Where the
library's message ends in advice for its callers (an option of a function:
:class:`~tprl.errors.UnreachableVerticesError`), the command's own advice
(a flag, a config key) replaces it.  Any other
exception is a bug: its traceback is printed with a line asking for a report,
and the exit status is 1.  Ctrl-C prints ``tprl: interrupted`` (status 130).
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
import traceback

from ..errors import TprlError, UnreachableVerticesError
from . import cache, data, face, population, robustness

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tprl",
        description="Three-polar radial-level (3PRL) description and comparison of 3D faces.",
    )
    parser.add_argument("--version", action=_Version, help="show program's version number and exit")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what each stage does (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in (face, data, population, cache, robustness):
        group.add_commands(sub)
    return parser


class _Version(argparse.Action):
    """``--version``: argparse's, with the version looked up when asked for (its metadata is slow to read)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from .. import __version__

        print(f"tprl {__version__}")
        parser.exit()


#: Errors a user can act on: reported as one line. Anything else is a bug and keeps its traceback.
_USER_ERRORS = (TprlError, OSError)


#: What a user of a command can do about vertices no geodesic reaches, unless the command says otherwise
#: (``set_defaults(unreachable_advice=...)``): the study's pre-processing keeps the landmarks' component.
_UNREACHABLE_ADVICE = ("keep only the face's component: set keep_component to 'landmarks' (the default) or 'largest' "
                       "in the [study.preprocess] table of the --config file")


def _message(exc, args) -> str:
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    if isinstance(exc, UnreachableVerticesError):  # the library's advice names function options
        return f"{exc.what}; {getattr(args, 'unreachable_advice', None) or _UNREACHABLE_ADVICE}"
    return str(exc)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = shlex.join(["tprl", *argv])  # what a command records of how its output was made
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.run(args)
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's status for SIGINT; outputs are written atomically
        print("tprl: interrupted", file=sys.stderr)
        return 130
    except _USER_ERRORS as exc:
        if args.verbose >= 2:  # -vv: the full traceback, for debugging
            raise
        print(f"tprl: error: {_message(exc, args)}", file=sys.stderr)
        return 2
    except Exception:  # a bug, not bad input: keep the traceback
        from .. import __version__

        traceback.print_exc()
        print(f"tprl: this is a bug in tprl {__version__}, not a problem with your input: please report it "
              "with the command and the traceback above", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
