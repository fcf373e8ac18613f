"""Command-line interface: ``python -m mie_core SUBCOMMAND ...``.

Subcommands are the modules of :mod:`mie_core.commands` (one file each). Bad input raises
:class:`mie_core.errors.MieSkyError`; it is printed as one line on stderr with exit status 2,
never as a traceback.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import sys

from mie_core import commands
from mie_core.errors import MieSkyError


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2 (argparse's
    own prints the usage block first)."""

    def error(self, message):
        message = " ".join(str(message).split())
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")

    def _get_values(self, action, arg_strings):
        # argparse drops a value "--" ("--lon=--") and hands the option an empty list
        if action.option_strings and action.nargs is None and arg_strings == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected a value, "
                       "got '--'")
        return super()._get_values(action, arg_strings)


def _command_modules():
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{commands.__name__}.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per module of :mod:`mie_core.commands`."""
    parser = OneLineParser(
        prog="python -m mie_core",
        description="Mie Sky core: Mie optics, Bruneton precomputed scattering, LUT bundles, "
        "sun position. Run 'python -m mie_core SUBCOMMAND --help' for the options of one.",
    )
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", title="subcommands")
    for module in _command_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def os_error_line(exc: OSError) -> str:
    """An OSError as one line naming the path (read-only folder, missing parent, a file
    used as a folder, disk full, ...)."""
    where = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    what = exc.strerror or str(exc) or type(exc).__name__
    return f"{where}: {what}" if where else what


def run_guarded(run, args) -> int:
    """Run a command: bad input (:class:`MieSkyError`) and file-system errors (OSError)
    are one line on stderr and status 2, never a traceback."""
    try:
        return int(run(args) or 0)
    except MieSkyError as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head: not an error of ours
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")
        return 0
    except MemoryError:
        print("error: out of memory: ask for smaller tables, fewer wavelengths or fewer "
              "combinations", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a one-line usage error (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except (TypeError, ValueError) as exc:  # argparse itself, e.g. on "--lat=--"
        print(f"error: {parser.prog}: {' '.join(str(exc).split())} (see --help)",
              file=sys.stderr)
        return 2
    if not hasattr(args, "_run"):
        parser.print_help()
        return 2
    return run_guarded(args._run, args)
