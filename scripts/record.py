#!/usr/bin/env python3
"""Run a benchmark script that prints one JSON document (its ``--json`` output) and keep that
output as a record a page can publish: the command, when it ran, the machine's load average before
and after (the 2-core VM's speed moves with load), the environment and its commit
(qpbench_husky.envinfo.write_record). The performance figures of docs/performance.md come from such records
(reports/performance/), through the snippets of qpbench_husky/report/page_figures.py.

    python scripts/record.py reports/performance/bench_beam.json -- python scripts/bench_beam.py --repeats 5 --json

Exit status: the command's. A command that printed its JSON document is recorded whatever its exit
status (a benchmark that missed its target exits 1: the record keeps ``exit_status``); one that printed
none writes nothing (2 when it exited 0).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[1] != "--":
        print(f"record: error: usage: {Path(__file__).name} OUT.json -- COMMAND...", file=sys.stderr)
        return 2
    from qpbench_husky.envinfo import load_average, write_record

    out, command = Path(argv[0]), argv[2:]
    before = load_average()
    proc = subprocess.run(command, stdout=subprocess.PIPE, text=True)
    try:
        result = json.loads(proc.stdout)
    except json.JSONDecodeError:
        if proc.returncode != 0:
            print(f"record: error: {' '.join(command)} exited with {proc.returncode}; nothing written", file=sys.stderr)
            return proc.returncode
        print(f"record: error: {' '.join(command)} printed no JSON document (give it --json)", file=sys.stderr)
        return 2
    # A script that measured and missed its target (exit 1) is kept too: the miss is a figure.
    write_record(out, result, command, before, exit_status=proc.returncode)
    print(f"record: {out}" + (f" (the command exited with {proc.returncode})" if proc.returncode else ""))
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
