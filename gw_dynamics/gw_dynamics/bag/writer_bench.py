"""Benchmark: gw-pointing's MCAP writer (:class:`gw_dynamics.bag.mcapio.McapWriter`) against
the ``mcap`` library's own ``mcap.writer.Writer``, on messages of the sizes a run records
(164 bytes: an arriving-beams message; 1 kB: a navigation solution), unchunked as the
per-node shards write and
chunked with zstd as the merged bag is: ``scripts/bench.sh --mcap-writer`` (or
``python -m gw_dynamics.bag.writer_bench``). Prints microseconds per message, best of
``--repeat`` runs (the least disturbed by other load), and checks both files read back the
same messages."""
from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path


def _messages(n: int, size: int):
    payload = bytes(range(256)) * (size // 256 + 2)
    msgs = [(k * 100_000_000, payload[k % 256:k % 256 + size]) for k in range(n)]
    assert all(len(d) == size for _, d in msgs)
    return msgs


def run_ours(path: Path, msgs, chunked: bool) -> float:
    from gw_dynamics.bag.mcapio import McapWriter
    t0 = time.perf_counter()
    w = McapWriter(path, chunked=chunked, compression='zstd')
    sid = w.add_schema('gw_msgs/msg/NavSolution', 'ros2msg', b'')
    cid = w.add_channel('/sc_a/navigation/solution', 'cdr', sid, {})
    for t, data in msgs:
        w.add_message(cid, t, data, t)
    w.close()
    return time.perf_counter() - t0


def run_library(path: Path, msgs, chunked: bool) -> float:
    from mcap.writer import CompressionType, Writer
    t0 = time.perf_counter()
    with open(path, 'wb') as fh:
        w = Writer(fh, chunk_size=(4 << 20) if chunked else 0,
                   compression=CompressionType.ZSTD if chunked else CompressionType.NONE,
                   use_chunking=chunked)
        w.start(profile='ros2', library='mcap')
        sid = w.register_schema('gw_msgs/msg/NavSolution', 'ros2msg', b'')
        cid = w.register_channel('/sc_a/navigation/solution', 'cdr', sid, {})
        for seq, (t, data) in enumerate(msgs):
            w.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq)
        w.finish()
    return time.perf_counter() - t0


def read_back(path: Path):
    from mcap.reader import make_reader
    with open(path, 'rb') as fh:
        return [(m.log_time, bytes(m.data)) for _, _, m in make_reader(fh).iter_messages()]


def main(argv: list[str] | None = None) -> int:
    from gw_dynamics.framework import cli
    ap = cli.parser('bench', "gw-pointing's MCAP writer against the mcap library's own writer, "
                    'on messages of the sizes a run records, unchunked (as the per-node shards '
                    'write) and chunked with zstd (as the merged bag is): microseconds per '
                    'message, best of --repeat runs; both files are checked to read back the '
                    'same messages.', quiet=False)
    ap.prog = 'scripts/bench.sh --mcap-writer'
    ap.add_argument('--messages', type=int, default=50_000, metavar='N',
                    help='messages per file (default 50000)')
    ap.add_argument('--repeat', type=int, default=5, metavar='R', help='runs, best kept (default 5)')
    ap.add_argument('--json', action='store_true', help='one JSON line instead of the table')
    a = ap.parse_args(argv)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for size in (164, 1024):
            msgs = _messages(a.messages, size)
            for chunked in (False, True):
                for name, fn in (('gw_pointing', run_ours), ('mcap_library', run_library)):
                    p = Path(d) / f'{name}.mcap'
                    best = min(fn(p, msgs, chunked) for _ in range(a.repeat))
                    got = read_back(p)
                    if got != msgs:
                        raise SystemExit(f'{name} wrote different messages ({len(got)} read back)')
                    out[f'{size}B {"chunked zstd" if chunked else "unchunked"} {name}'] = \
                        round(best / len(msgs) * 1e6, 3)
                    os.remove(p)
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f'{k:45s} {v:8.3f} us/message')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
