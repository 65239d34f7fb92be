"""The ``platoon`` command: one subcommand per job, each in its own module.

Every subcommand module has ``add_parser(subparsers)``, which registers its arguments
and sets ``func``. Bad input anywhere ends in one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from platoon_ros.errors import InputError, PlatoonError

# Subcommand modules, in the order ``platoon --help`` lists them.
COMMANDS = [
    "platoon_ros.commands.run",
    "platoon_ros.commands.demo",
    "platoon_ros.commands.bag",
    "platoon_ros.commands.analyze",
    "platoon_ros.commands.paper",
    "platoon_ros.commands.experiments",
    "platoon_ros.commands.record",
    "platoon_ros.commands.replay",
    "platoon_ros.commands.stability",
    "platoon_ros.commands.controllers",
    "platoon_ros.commands.sweep",
    "platoon_ros.commands.host",
]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(InputError):
    """Bad input from the user: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + error
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="platoon",
        description="Look-to-the-leader platoons (Hui & Zhang) as ROS 2 software: run scenarios on an "
        "in-process engine or a distributed ROS 2 graph, record MCAP bags, analyse them.",
        epilog="Run 'platoon COMMAND --help' for each command's options.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as err:  # ScenarioError, BagError, LaunchError, UsageError, any bad input: one line
        print(f"platoon {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except PlatoonError as err:  # a failure the package raised on purpose, not bad input
        print(f"platoon {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"platoon {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away: stop quietly, as other Unix tools do
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED


def _one_line(err: Exception) -> str:
    from platoon_ros.untrusted import SHOW_CHARS

    text = " ".join(str(err).split())  # one line whatever the message held
    limit = 8 * SHOW_CHARS  # a message quoting several short values; never a whole file
    return text if len(text) <= limit else text[: limit - 3] + "..."


def main_exit() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    main_exit()
