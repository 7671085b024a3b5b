"""One convention for every ``scripts/*.sh`` command line (README, "Command-line conventions").

- ``-h``/``--help`` prints usage, every option with its default, the outputs and the exit
  status, and exits 0 without setting anything up or running anything;
- ``-q``/``--quiet`` silences progress lines; errors, warnings and results are still printed;
- progress, warnings and errors go to stderr, results a script prints go to stdout;
- the exit status means the same everywhere (``EXIT_*`` below).

This module imports the standard library only, so that help is instant.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_OK = 0
EXIT_FAILED = 1          # the run, a check or a requirement failed (the error says which)
EXIT_USAGE = 2           # bad usage, configuration or input: nothing was started or written
EXIT_PARTIAL = 3         # a result was produced from partial or damaged input (it says so)
EXIT_INTERRUPTED = 130   # SIGINT/SIGTERM: what was written so far stays readable

EXIT_STATUS = ('Exit status: 0 done; 1 failed (the error names what); 2 bad usage, '
               'configuration or input (nothing started); 3 partial result from damaged or '
               'partial input (said in the output); 130 interrupted (what was written stays '
               'readable).')


def _scenario_dir() -> Path:
    return Path(__file__).resolve().parents[2] / 'config' / 'scenarios'


def scenario_names() -> list[str]:
    """The scenarios shipped with gw_dynamics (config/scenarios/*.yaml), for help texts."""
    return sorted(p.stem for p in _scenario_dir().glob('*.yaml'))


def _int_in(text: str, lo: int, hi: int, what: str) -> int:
    import argparse
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{what}: an integer expected, got {text!r}') from None
    if not lo <= v <= hi:
        raise argparse.ArgumentTypeError(f'{what} must be {lo}-{hi}, got {v}')
    return v


def domain_id(text: str) -> int:
    """argparse type of --domain-id: a ROS domain id, 0-232 (what DDS accepts)."""
    return _int_in(text, 0, 232, 'a ROS domain id')


def seed(text: str) -> int:
    """argparse type of --seed: 0 to 2^63-1 (a run seed the parameter files carry)."""
    return _int_in(text, 0, 2**63 - 1, 'a run seed')


def scenario_help(default: str) -> str:
    names = ', '.join(scenario_names()) or 'see gw_dynamics/config/scenarios/'
    return f'scenario name ({names}) or a params file (default: {default})'


class _Parser(argparse.ArgumentParser):
    """An unknown option is named first, before any missing required argument (argparse
    would only say what is missing)."""

    def parse_known_args(self, args=None, namespace=None):
        argv = list(sys.argv[1:] if args is None else args)
        nargs = {o: a.nargs for a in self._actions for o in a.option_strings}
        skip = False
        for tok in argv:
            if tok == '--':
                break
            if skip:
                skip = False
                continue
            if not tok.startswith('-') or tok == '-' or self._negative_number_matcher.match(tok):
                continue
            name = tok.split('=', 1)[0]
            known = [o for o in nargs if o == name or (name.startswith('--') and
                                                             o.startswith(name))]
            if not known:
                if not (len(name) > 2 and name[1] != '-' and name[:2] in nargs):
                    self.error(f'unrecognized argument: {tok}')   # -pNAME:=V is -p NAME:=V
                continue
            n = nargs[known[0]] if len(known) == 1 else 0
            skip = '=' not in tok and (n is None or (isinstance(n, int) and n > 0))
        return super().parse_known_args(args, namespace)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's and epilog's line breaks, wraps option help."""

    def __init__(self, prog):
        super().__init__(prog, max_help_position=32, width=100)


def parser(script: str, description: str, epilog: str = '', quiet: bool = True,
           quiet_help: str = 'no progress lines (errors, warnings and results are still printed)'
           ) -> argparse.ArgumentParser:
    """The argument parser of ``scripts/SCRIPT.sh``: its name as prog, the description and
    epilog kept as written, the exit status appended, ``-q/--quiet`` unless quiet=False."""
    epilog = (_fill(epilog).rstrip() + '\n' if epilog else '') + _wrap(EXIT_STATUS)
    ap = _Parser(prog=f'scripts/{script}.sh', description=_fill(description),
                                 epilog=epilog, formatter_class=_Formatter)
    if quiet:
        ap.add_argument('-q', '--quiet', action='store_true', help=quiet_help)
    return ap


def _wrap(text: str, width: int = 92) -> str:
    import textwrap
    return '\n'.join(textwrap.wrap(text, width))


def _fill(text: str, width: int = 92) -> str:
    """Wrap the lines longer than ``width``; shorter lines (a table, an example) stay."""
    return '\n'.join(_wrap(line, width) if len(line) > width and not line[:1].isspace()
                     else line for line in text.split('\n'))


def usage_error(prog: str, message: str) -> int:
    """Print ``prog: error: message`` to stderr (argparse's form) and return EXIT_USAGE."""
    print(f'{prog}: error: {message}', file=sys.stderr)
    return EXIT_USAGE


def progress(quiet: bool, prog: str, message: str) -> None:
    if not quiet:
        print(f'{prog}: {message}', file=sys.stderr, flush=True)
