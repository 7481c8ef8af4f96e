"""The ``snn`` command: a thin layer over the public functions. Each module in this package defines
``register(subparsers)``, adding its sub-commands; errors print one line and exit non-zero."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from encoders.errors import EventIOError


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (``snn CMD: error: ...``, with where to look), not the usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="snn", description="mahowald: spiking networks for event cameras")
    from mahowald import __version__
    p.add_argument("--version", action="version", version=f"snn (mahowald) {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    return p


def _one_line_warning(message, category, filename, lineno, line=None):
    """Warnings as one line, ``warning: ...``, without the file, line and source line Python prints by default
    (a ``formatwarning``: tools that record warnings themselves, such as pytest, still get them)."""
    return "warning: " + " ".join(str(message).split()) + "\n"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import warnings
    shown, warnings.formatwarning = warnings.formatwarning, _one_line_warning
    try:
        rc = args.func(args)
        return int(rc or 0)
    except BrokenPipeError:
        return 0
    except (CLIError, EventIOError, OSError, ValueError) as e:
        msg = " ".join(str(e).split()) if not isinstance(e, OSError) or not e.strerror else \
            f"{e.filename + ': ' if e.filename else ''}{e.strerror}"
        print(f"snn {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"snn {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = shown


if __name__ == "__main__":
    sys.exit(main())
