"""``scripts/host.sh --join ADDRESS:PORT --host NAME --key-file FILE``: this machine carries
host NAME of a run over hosts whose coordinator (``scripts/run.sh --hosts PLAN``, where NAME
has ``launcher: join``) listens on ADDRESS:PORT. See :mod:`gw_dynamics.runner.join`."""
from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path

from gw_dynamics.framework import cli


def _parser():
    ap = cli.parser(
        'host', 'Carry one host of a run over hosts: join its coordinator, start the '
        'processes it places here (with this checkout), send their progress while they run '
        'and their files (shards, logs) back at the end. The coordinator is `scripts/run.sh '
        '--hosts PLAN` on another machine, where this host has "launcher: join"; either may '
        'be started first. Nothing is shared but the network: no file system, no ssh.',
        'The key file holds the shared secret of the plan\'s coordinator.key_file (make one '
        'with `scripts/host.sh --make-key FILE` and copy it to every host). This checkout must '
        'be the coordinator\'s code (the same commit): another one is refused, named.')
    ap.add_argument('--join', metavar='ADDRESS:PORT', help='the coordinator to join')
    ap.add_argument('--host', metavar='NAME', help='which host of the plan this machine is')
    ap.add_argument('--key-file', type=Path, metavar='FILE',
                    help='the shared key; - : the first line of standard input, and the end of '
                    'standard input then stops this host as a hang-up does (how the coordinator '
                    'starts an agent over ssh: launcher {ssh: DEST, join: true})')
    ap.add_argument('--workdir', type=Path, metavar='DIR', default=None,
                    help='where the processes\' files go here (default: a new temporary '
                    'directory, removed once its files are collected)')
    ap.add_argument('--tmpdir', type=Path, metavar='DIR', default=None,
                    help='make the default temporary work directory in DIR (a new one for '
                    'each run, removed once its files are collected)')
    ap.add_argument('--keep', action='store_true',
                    help='keep the work directory after the run')
    ap.add_argument('--timeout', type=float, default=600.0, metavar='S',
                    help='how long to keep trying to reach the coordinator (default 600 s)')
    ap.add_argument('--make-key', type=Path, metavar='FILE', default=None,
                    help='write a new random key file (mode 600) and exit')
    return ap


def _line(fd: int) -> bytes:
    """One line of ``fd``, read a byte at a time (nothing after it is taken from the input)."""
    out = bytearray()
    while len(out) < 4096:
        b = os.read(fd, 1)
        if not b or b == b'\n':
            break
        out += b
    return bytes(out)


def watch_input(fd: int) -> threading.Thread:
    """The end of the input ``fd`` (the coordinator's ssh session gone: no hang-up reaches
    a command without a terminal) is a SIGHUP to this process. Read unbuffered: a thread
    blocked in a buffered reader would hold its lock at the interpreter's exit."""
    def watch():
        try:
            while os.read(fd, 4096):
                pass
        except OSError:
            pass
        os.kill(os.getpid(), signal.SIGHUP)
    t = threading.Thread(target=watch, name='stdin-lifeline', daemon=True)
    t.start()
    return t


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from gw_dynamics.runner import join as J
    if args.make_key is not None:
        try:
            J.make_key(args.make_key)
        except FileExistsError:
            return cli.usage_error(ap.prog, f'{args.make_key} exists (not overwritten)')
        except OSError as exc:
            return cli.usage_error(ap.prog, f'cannot write {args.make_key}: {exc.strerror}')
        print(args.make_key)
        return cli.EXIT_OK
    missing = [o for o, v in (('--join', args.join), ('--host', args.host),
                              ('--key-file', args.key_file)) if v is None]
    if missing:
        return cli.usage_error(ap.prog, f'{", ".join(missing)} required (or --make-key FILE)')
    addr, _, port = args.join.rpartition(':')
    if not addr or not port.isdigit() or not 1 <= int(port) <= 65535:
        return cli.usage_error(ap.prog, f'--join ADDRESS:PORT, got {args.join!r}')
    if not args.timeout > 0:
        return cli.usage_error(ap.prog, f'--timeout must be > 0, got {args.timeout}')
    from gw_dynamics.framework.params import ConfigError
    from_stdin = str(args.key_file) == '-'
    try:
        key = (J.check_key(_line(sys.stdin.fileno()), 'the join key on standard input')
               if from_stdin else J.read_key(args.key_file))
    except ConfigError as exc:
        return cli.usage_error(ap.prog, str(exc))
    made = args.workdir is None
    if made and args.tmpdir is not None:
        try:
            args.tmpdir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return cli.usage_error(ap.prog, f'--tmpdir {args.tmpdir}: {exc.strerror}')
    workdir = Path(tempfile.mkdtemp(prefix=f'gw_join_{args.host}_', dir=args.tmpdir)) if made \
        else args.workdir
    if not made and workdir.exists() and any(workdir.iterdir()):
        return cli.usage_error(ap.prog, f'--workdir {workdir} is not empty')
    agent = J.Agent(addr, int(port), key, args.host, workdir.resolve(), J.repo_root(),
                    timeout_s=args.timeout, quiet=args.quiet)
    def interrupt(signum, frame):
        if agent.stopping:               # stopping its processes already: let it finish
            return
        raise KeyboardInterrupt(signal.Signals(signum).name)
    # a hang-up (the operator's ssh session closed) or a kill stops the processes in order
    # (Agent.run ends them whatever ends it)
    signal.signal(signal.SIGTERM, interrupt)
    signal.signal(signal.SIGHUP, interrupt)
    # and SIGINT, whatever it inherited (started in the background of a shell without job
    # control, it comes ignored): Ctrl-C or kill -INT as the usage says
    signal.signal(signal.SIGINT, interrupt)
    try:
        if from_stdin:               # (its SIGHUP may come at once: inside the try)
            watch_input(sys.stdin.fileno())
        rc = agent.run()
    except J.JoinError as exc:
        print(f'{ap.prog}: {exc}', file=sys.stderr)
        rc = cli.EXIT_USAGE if 'refused' in str(exc) else cli.EXIT_FAILED
    except KeyboardInterrupt:
        rc = cli.EXIT_INTERRUPTED
    collected = agent.collected_ok
    if made and collected and not args.keep:
        shutil.rmtree(workdir, ignore_errors=True)
    elif workdir.exists() and any(workdir.iterdir()):
        print(f'{ap.prog}: this host\'s files are kept in {workdir}', file=sys.stderr)
    return rc


if __name__ == '__main__':
    sys.exit(main())
