"""The ``rasterkern`` command line.

Subcommands live in their own modules and are imported only when used; each module offers
``add_arguments(parser)`` and ``run(args) -> int``. Errors a user can fix print one line,
``rasterkern: error: ...``, and exit with status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import sys
import warnings

# name -> (module, one-line help)
COMMANDS = {
    "render": ("rasterkern.cli_render", "render a scene file (or the built-in default scene) to an image"),
    "warmup": ("rasterkern.warmup", "compile and cache every algorithm's kernels now (--shaders: "
                                    "the built-in shaders' too), so later runs start fast"),
    "batch": ("rasterkern.cli_batch", "render the frames of a job file (animations, sweeps, datasets), resumably"),
    "chart": ("rasterkern.cli_chart", "measure speed against accuracy of every shading algorithm and chart it"),
    "bench": ("rasterkern.benchmark", "measure what each shading mode costs, against llvmpipe and numpy, in one run"),
}


class UserError(Exception):
    """An error in what the user asked for; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """Reports a bad option like every other user error: one line, exit status 2."""

    def error(self, message: str):
        self.exit(2, f"rasterkern: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    parser = _Parser(
        prog="rasterkern",
        description="CPU software rasterizer: flat, Gouraud and Phong shading, Numba kernels.")
    parser.add_argument("--version", action="version", version=f"rasterkern {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--debug", action="store_true", help="show a traceback on errors")
        p.set_defaults(_module=module)
        _add_arguments_lazily(p, module)
    return parser


def _add_arguments_lazily(parser: argparse.ArgumentParser, module: str) -> None:
    # Importing a subcommand module must stay cheap (no Numba compilation at import time).
    importlib.import_module(module).add_arguments(parser)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    shown = warnings.showwarning
    if not getattr(args, "debug", False):
        warnings.showwarning = _one_line_warning
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except KeyboardInterrupt:
        print("rasterkern: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (| head): nothing is left to say; stop quietly, as
        # other command-line tools do (stdout pointed at nothing so the exit's flush is silent)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except (UserError, ValueError, TypeError, OSError) as exc:
        if getattr(args, "debug", False):
            raise
        print(f"rasterkern: error: {_first_line(exc)}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # (an image or mesh larger than this machine holds)
        if getattr(args, "debug", False):
            raise
        print(f"rasterkern: error: out of memory: {_first_line(exc)}", file=sys.stderr)
        return 1
    finally:
        warnings.showwarning = shown


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as the command line gives it: one line, without the Python source line."""
    text = str(message).strip()
    print(f"rasterkern: warning: {text.splitlines()[0] if text else category.__name__}",
          file=sys.stderr if file is None else file)


def console_main() -> int:
    """The ``rasterkern`` console script: :func:`main`, then an exit that skips the final
    garbage collection over every object still alive (they are freed all the same): once Numba
    has loaded kernels that pass took ~0.15 s of a one-frame render."""
    try:
        code = main()
    except KeyboardInterrupt:   # Ctrl-C while the subcommands' modules load (main takes it later)
        print("rasterkern: interrupted", file=sys.stderr)
        return 130
    gc.freeze()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console_main())
