"""What every `flightctl` subcommand shares: logging options, `--json OUT|-`, Ctrl-C.

`add_common_options` is applied by `flightctl.cli.build_parser` to every registered
subcommand, so a new subcommand gets `-v`/`-q`/`--log-level` without doing anything.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
INTERRUPTED_EXIT = 130  # 128 + SIGINT, what a shell reports for a command ended by Ctrl-C


def add_common_options(parser: argparse.ArgumentParser, *, top_level: bool = False) -> None:
    """`-v`, `-q`, `--log-level`. On a subcommand their defaults are suppressed, so an option
    given before the subcommand is not overwritten by the subcommand's default."""
    default = None if top_level else argparse.SUPPRESS
    group = parser.add_argument_group("logging")
    group.add_argument("-v", "--verbose", action="store_const", const="INFO", dest="log_level",
                       default=default, help="log progress (INFO)")
    group.add_argument("-q", "--quiet", action="store_const", const="ERROR", dest="log_level",
                       default=default, help="log errors only")
    group.add_argument("--log-level", type=str.upper, choices=LOG_LEVELS, dest="log_level",
                       default=default, help="log level (default INFO for code generation, "
                                             "WARNING otherwise)")


def configure_logging(level_name: str | None) -> None:
    """The root logger at `level_name`; without one at WARNING, but code-generation progress
    (a first run compiles for 10-20 s) still shows at INFO unless -q/--log-level says no."""
    level = getattr(logging, level_name) if level_name else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        force=True)
    if level_name is None:
        logging.getLogger("flightctl.codegen").setLevel(logging.INFO)


def add_json_option(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--json", metavar="OUT", help=f"write {what} as JSON to OUT "
                                                      "('-': standard output)")


def json_to_stdout(args) -> bool:
    """True when `--json -` takes standard output (the human summary then goes to stderr)."""
    return getattr(args, "json", None) == "-"


def human_stream(args):
    return sys.stderr if json_to_stdout(args) else sys.stdout


def write_json(path: str, record, *, indent: int | None = None) -> None:
    """`record` as JSON to the file `path`, or to standard output for '-'."""
    if path == "-":
        json.dump(record, sys.stdout, indent=indent, allow_nan=True)
        sys.stdout.write("\n")
        sys.stdout.flush()
        return
    with open(path, "w") as fh:
        json.dump(record, fh, indent=indent)
