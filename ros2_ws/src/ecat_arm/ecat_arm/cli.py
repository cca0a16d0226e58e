"""``ecat-arm``: the project's one command line.

Each subcommand lives in ``ecat_arm.commands.<name>`` with ``add_arguments(parser)`` and
``run(args) -> int``. Exit codes: 0 success, 1 the run failed, 2 bad input. Ctrl-C is a stop,
not a failure: a command stopped by it ends 0 once it has stopped cleanly (every graph it ran
stopped, every bag it was writing finalised, no half-written output), the code of the run
where the command decides it (``run`` through the graph: 1 if a node had died).
"""
from __future__ import annotations

import sys

# Only sys at module level (loaded with the interpreter): an import here would run before
# main's try, where a Ctrl-C ends in a traceback. TYPE_CHECKING as typing's, not importing it.
TYPE_CHECKING = False
if TYPE_CHECKING:
    import argparse
    from types import ModuleType
    from typing import NoReturn

COMMANDS = {
    'run': 'run an experiment: the whole graph, composed, one process per node, or in-process',
    'bench': "reproduce the paper's tables (table1, harmonic, table2, all)",
    'report': 'metrics, tables and figures from recorded bags',
    'replay': 'republish a bag with its original QoS and /clock',
    'export': 'write the topics of a bag as CSV or Parquet tables, one file per topic',
    'param': 'list, get or set parameters of a running node',
    'perf': 'measure real-time factor and latency of the graph',
    'sweep': 'run an experiment over a grid of parameter values on Ray (in-process runs)',
    'robustness': 'a Monte-Carlo study of an experiment over varied plant parameters (Ray)',
    'tune': 'search gains with Optuna against an objective over a set of plants (Ray)',
    'slaves': 'serve the emulated EtherCAT segment (7 CiA 402 drives and the arm) on an interface',
}


class UsageError(Exception):
    """Bad input found after argument parsing: printed as one line, exit code 2."""


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    import argparse
    import importlib

    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse's convention)
            self.exit(2, f'{self.prog}: error: {message}\n')

    parser = Parser(prog='ecat-arm', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=Parser)
    modules: dict[str, ModuleType] = {}
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module = importlib.import_module(f'ecat_arm.commands.{name}')
        module.add_arguments(p)
        modules[name] = module
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    command = ''
    try:
        from ecat_arm.runtime.environment import apply_defaults
        apply_defaults()
        parser, modules = build_parser()  # imports every command: a Ctrl-C may come here too
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        command = f' {args.command}'
        return int(modules[args.command].run(args))
    except UsageError as exc:
        print(f'ecat-arm{command}: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ImportError) as exc:
        # Reached only once the command has unwound: its graph stopped, its bag finalised
        # (a failure while doing so is raised instead and is not a clean stop). A Ctrl-C
        # while a C extension initialises comes as an ImportError caused by it.
        if not _interrupted(exc):
            raise
        print(f'ecat-arm{command}: stopped (Ctrl-C)', file=sys.stderr)
        return 0
    finally:
        _forget_caught_interrupt()


def _interrupted(exc: BaseException | None) -> bool:
    """``exc`` is a KeyboardInterrupt or was caused by one."""
    seen = 0
    while exc is not None and seen < 10:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return False


def _forget_caught_interrupt() -> None:
    """CPython marks a KeyboardInterrupt that leaves code run by exec() or eval() of a string
    as unhandled (``_Py_UnhandledKeyboardInterrupt``) even once it is caught, and ``python -m``
    then ends the process by SIGINT after main returned its code. Dataclasses and namedtuples
    build their methods so, at import: a Ctrl-C during start-up often lands there. A string
    exec that completes clears the mark (a KeyboardInterrupt main lets through is marked again
    as it leaves)."""
    exec('pass')


if __name__ == '__main__':
    # Run the imported module's main, not this __main__ copy's: the commands raise
    # ecat_arm.cli.UsageError, which this copy's except clause would not catch.
    from ecat_arm.cli import main as _package_main
    sys.exit(_package_main())
