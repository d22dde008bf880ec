"""Compile time of one cfmest command, per module and function (a script, not a test): docs/performance.md, "Cold start".

Runs ``cfmest ARGS...`` in this process with a listener on Numba's ``numba:compile`` events (which fire
only when a function is compiled, not when it is loaded from the disk cache) and prints, on stderr, the
total wall and CPU time, the seconds inside compiles per module and per function (exclusive of the
functions each compile compiles in turn), the functions compiled more than once (several signatures) and
the top-level compiles with everything they call.

Usage (a cold cache: delete the cache files first)::

    find cfmest -name '*.nbi' -o -name '*.nbc' | xargs rm -f
    /usr/bin/time -v python benchmarks/cold_start.py demo -o /tmp/demo -q
"""
from __future__ import annotations

import collections
import sys
import time

from numba.core import event as ev

stack: list = []
exclusive: collections.Counter = collections.Counter()
top: collections.Counter = collections.Counter()
modules: collections.Counter = collections.Counter()
count: collections.Counter = collections.Counter()
signatures = collections.defaultdict(list)


class _Listener(ev.Listener):
    def on_start(self, event):
        stack.append([time.perf_counter(), 0.0, event.data])

    def on_end(self, event):
        t0, nested, data = stack.pop()
        dt = time.perf_counter() - t0
        f = data["dispatcher"].py_func
        name = f"{f.__module__}.{f.__qualname__}"
        exclusive[name] += dt - nested
        modules[f.__module__] += dt - nested
        count[name] += 1
        signatures[name].append(str(data.get("args"))[:300])
        if stack:
            stack[-1][1] += dt
        else:
            top[name] += dt


def main(argv: list[str]) -> None:
    ev.register("numba:compile", _Listener())
    t0, c0 = time.perf_counter(), time.process_time()
    from cfmest.app.cli import main as cli

    cli(argv)
    out = sys.stderr
    print(f"total wall {time.perf_counter() - t0:.1f} s, process CPU {time.process_time() - c0:.1f} s; "
          f"inside compiles {sum(exclusive.values()):.1f} s (wall)", file=out)
    print("per module (exclusive):", file=out)
    for k, v in modules.most_common():
        print(f"  {v:6.2f} s  {k}", file=out)
    print("per function (exclusive; top 30):", file=out)
    for k, v in exclusive.most_common(30):
        print(f"  {v:6.2f} s  {k}", file=out)
    print("cfmest functions compiled more than once:", file=out)
    for k, v in count.items():
        if v > 1 and k.startswith("cfmest"):
            print(f"  {k}: {v}", *signatures[k], sep="\n      ", file=out)
    print("top-level compiles (with what they call):", file=out)
    for k, v in top.most_common():
        print(f"  {v:6.2f} s  {k}", file=out)


if __name__ == "__main__":
    main(sys.argv[1:])
