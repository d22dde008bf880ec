"""Progress on stderr: counted stages (:class:`Progress`: frames, trials, method runs) and long stages
without a counter (:class:`stage`: the model converted, the kernel compiled or loaded, the figures drawn),
and how much the command line reports (:func:`set_verbosity`: ``-q``, default, ``-v``).

On a terminal, a tqdm bar or a one-line notice rewritten in place, shown once a stage has lasted a second;
elsewhere (a log file, a pipe, a cluster job's output) plain lines beginning ``cfmest: progress:``, one
every :data:`PLAIN_EVERY` seconds, so that a log shows that a long run is alive without a line per frame. Standard library only at import
(tqdm is imported when a bar is first drawn), so that the command line's start-up stays light.
"""
from __future__ import annotations

import sys
import time as _time

#: how much the command line reports on stderr (:func:`set_verbosity`): 0 errors only (``-q``), 1 warnings and
#: progress (default), 2 also each stage's time (``-v``); the library's own default is 1 with progress off
_VERBOSITY = {"level": 1, "stages": False}
#: s: a stage shows itself on a terminal after this long; off a terminal, one line every ``PLAIN_EVERY``
TTY_AFTER, PLAIN_EVERY = 1.0, 5.0
#: how every progress line off a terminal begins (so that a log can leave them out: ``grep -v``)
PREFIX = "cfmest: progress: "


def set_verbosity(level: int, stages: bool = True) -> None:
    """How much the command line reports (``-q`` 0, default 1, ``-v`` 2); ``stages``: show long stages
    (:func:`stage`) at all (the command line: yes unless ``-q``)."""
    _VERBOSITY["level"], _VERBOSITY["stages"] = int(level), bool(stages) and level > 0


def verbosity() -> int:
    return _VERBOSITY["level"]


def _stderr_tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class Progress:
    """Progress of a counted stage (frames, trials, method runs) on stderr, for runs longer than a second.

    On a terminal a tqdm bar (:mod:`tqdm`, drawn on one line); elsewhere (a log, a pipe, a cluster job's
    output) one plain line every :data:`PLAIN_EVERY` seconds, ``cfmest: progress: <what>: done/total (p %)``, and a
    last one when a shown stage ends. Call it as ``progress(done, total)``, as
    :meth:`~cfmest.method.estimator.Estimator.estimate` does; :meth:`close` at the end.
    """

    def __init__(self, enabled: bool, what: str = "frames"):
        self.tty = _stderr_tty()
        self.enabled, self.what = bool(enabled) and _VERBOSITY["level"] > 0, what
        self.t0 = _time.perf_counter()
        self.last = 0.0
        self.shown = False
        self.total = self.done = 0
        self._bar = None

    def __call__(self, done: int, total: int):
        self.total, self.done = total, done
        if not self.enabled:
            return
        now = _time.perf_counter() - self.t0
        if self.tty:
            if self._bar is None and now > TTY_AFTER and done < total:
                from tqdm import tqdm

                self._bar = tqdm(total=total, initial=0, unit=self.what.split()[0].rstrip("s") or "it",
                                 desc=f"cfmest: {self.what}", file=sys.stderr, leave=False, dynamic_ncols=True)
            if self._bar is not None:
                self._bar.total = total
                self._bar.update(done - self._bar.n)
                self.shown = True
        elif now - self.last >= PLAIN_EVERY:
            self.last, self.shown = now, True
            print(f"{PREFIX}{self.what}: {done}/{total} ({100 * done / max(total, 1):.0f} %), {now:.0f} s",
                  file=sys.stderr, flush=True)

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self.shown and not self.tty:
            print(f"{PREFIX}{self.what}: {self.total}/{self.total} (100 %), "
                  f"{_time.perf_counter() - self.t0:.0f} s", file=sys.stderr, flush=True)
        self.shown = False


class stage:
    """A long stage without a counter (the model converted, the kernel compiled or loaded, the figures
    drawn), shown while it runs: on a terminal a one-line notice once it has lasted :data:`TTY_AFTER`
    (rewritten with the seconds), elsewhere one line every :data:`PLAIN_EVERY` seconds; with ``-v``
    (:func:`set_verbosity`) one line with its time when it ends. Silent unless the command line turned
    stages on. A context manager: ``with stage("drawing the figures"): ...``; ``note`` set inside the
    block is added to the ``-v`` line."""

    def __init__(self, label: str):
        self.label, self.note = label, ""
        self.on = _VERBOSITY["stages"]
        self._stop = None

    def __enter__(self):
        self.t0 = _time.perf_counter()
        if self.on:
            import threading

            self._stop = threading.Event()
            self._shown = False
            self._thread = threading.Thread(target=self._beat, daemon=True, name="cfmest-stage")
            self._thread.start()
        return self

    def _beat(self):
        tty = _stderr_tty()
        wait = TTY_AFTER if tty else PLAIN_EVERY
        while not self._stop.wait(wait):
            el = _time.perf_counter() - self.t0
            if tty:
                print(f"\rcfmest: {self.label}... {el:.0f} s", end="", file=sys.stderr, flush=True)
                wait = 1.0
            else:
                print(f"{PREFIX}{self.label}... {el:.0f} s", file=sys.stderr, flush=True)
                wait = PLAIN_EVERY
            self._shown = True

    def __exit__(self, *exc):
        el = _time.perf_counter() - self.t0
        if self._stop is not None:
            self._stop.set()
            self._thread.join()
            if self._shown and _stderr_tty():
                print("\r\033[K", end="", file=sys.stderr, flush=True)
        if self.on and _VERBOSITY["level"] >= 2 and not any(exc):
            print(f"cfmest: {self.label}: {el:.2f} s{' (' + self.note + ')' if self.note else ''}", file=sys.stderr,
                  flush=True)
        self.elapsed = el
        return False
