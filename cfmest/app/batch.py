"""Many trials at once: ``cfmest batch MANIFEST.csv -o OUT`` and :func:`run_batch`.

A batch is a list of :class:`Trial` (a model, a motion, optionally measured loads, and the
options of ``cfmest estimate``), read from a CSV manifest (:func:`read_manifest`) or found in
a folder of subjects by globs (:func:`discover`). Each trial is the same computation as
``cfmest estimate`` (:func:`cfmest.app.pipeline.run_estimation` then
:func:`cfmest.app.outputs.write_outputs`), written into ``OUT/<name>/``; ``OUT/trials.csv``
holds one row per trial.

Guarantees:

* **Atomic trials.** A trial is computed and written into a staging folder under
  ``OUT/.cfmest-batch/tmp/`` and renamed into ``OUT/<name>`` only when complete; an
  interrupted batch (Ctrl-C, a killed worker) leaves no half-written trial folder, and a
  stale staging folder is removed by the next run.
* **Resumable.** Each trial folder holds ``batch_record.json`` with the trial's key,
  ``sha256`` of (cfmest version, trial name, the contents of every input file — model,
  motion, measured loads and the data file an ExternalLoads document names, weights and
  exoskeleton files — and the options). A trial whose record has the same key is not
  computed again (status ``skipped``); a failure is recorded too, and is retried only
  with ``retry_failed`` (a deterministic failure would fail again).
* **Isolated failures.** A failing trial gives a row with status ``failed`` and its one-line
  error; the other trials go on. A lost worker process (killed, out of memory) fails no batch:
  the trials it may have been computing run again, each alone in a fresh worker, and only a
  trial whose worker dies again fails (:meth:`_Engine.run`). ``trials.csv`` is always written,
  on Ctrl-C too (trials not run: status ``cancelled``; no trial starts after Ctrl-C).
* **Nothing of the user's replaced.** A trial folder is replaced only if cfmest made it, and
  ``OUT``'s own files follow the output rule (:func:`check_batch_output`, docs/outputs.md).
* **Workers die with the batch** (``prctl(PR_SET_PDEATHSIG)`` on Linux and a parent-pid watch,
  :func:`_worker_init`): killing ``cfmest batch`` leaves no worker running.
* **One conversion per model.** An ``.osim`` model is converted once per batch (and kept,
  keyed by its content, in ``OUT/.cfmest-batch/models/`` for later runs) to a URDF and
  sidecar; a worker loads that (a few milliseconds) once and keeps it for the following
  trials of the same model. Loading the converted URDF gives bit-for-bit the model that
  :meth:`cfmest.model.Model.from_osim` builds (which parses the same URDF text), so the
  results equal ``cfmest estimate``'s.
* **Same results however it runs.** Serial, ``jobs`` processes, or a Dask cluster: each trial
  is computed by the same function on the same inputs in a fresh model state, so tables
  and files are identical (only the timings in ``*_summary.json`` and ``timings.csv`` differ).

Workers share the file system with the caller (inputs are read and outputs written by
path), as on one machine or a cluster with a shared disk.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import sys
import threading
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import CfmestError, InputError

if TYPE_CHECKING:
    from .job import TrialJob

#: manifest columns and options naming the options of ``cfmest estimate`` (value options)
VALUE_OPTIONS = {"weights": "--weights", "grid": "--grid", "flight_force": "--flight-force",
                 "ground_height": "--ground-height", "cutoff": "--cutoff", "filter": "--filter",
                 "filter_order": "--filter-order", "feet": "--feet", "exo": "--exo",
                 "continuity": "--continuity", "mode": "--mode"}
#: ... and the switches
SWITCH_OPTIONS = {"no_plots": "--no-plots", "allow_missing_coordinates": "--allow-missing-coordinates",
                  "b3d_accelerations": "--b3d-accelerations"}
OPTIONS = tuple(VALUE_OPTIONS) + tuple(SWITCH_OPTIONS)
TRIAL_COLUMNS = ("name", "model", "motion", "measured")
STATUSES = ("done", "failed", "skipped")
RECORD = "batch_record.json"
WORK = ".cfmest-batch"  #: hidden working folder inside OUT (model cache, staging)
_TRUE = {"1", "true", "yes", "y", "on", "x"}
_FALSE = {"", "0", "false", "no", "n", "off"}
_CHUNK = 1 << 20


@dataclass(frozen=True)
class Trial:
    """One trial of a batch: inputs (absolute paths) and the ``cfmest estimate`` options.

    Attributes:
        name: output folder below OUT (``/`` allowed, e.g. ``subject01/walk1``).
        options: sorted ``(option, value)`` pairs, option names of :data:`OPTIONS`; a switch's
            value is ``"true"``; file-valued options hold absolute paths.
        where: ``(manifest path, line)`` the trial came from, for error messages.
        trial: the trial of a ``.b3d`` model (whose ``motion`` is the file itself).
    """

    name: str
    model: str
    motion: str
    measured: str | None = None
    options: tuple = ()
    where: tuple = ()
    trial: str | None = None

    @property
    def is_b3d(self) -> bool:
        return Path(self.model).suffix.lower() == ".b3d"

    def option(self, name: str, default=None):
        return dict(self.options).get(name, default)

    def argv(self) -> list[str]:
        """The ``cfmest estimate`` command line of this trial (output folder ``-o`` a placeholder)."""
        if self.is_b3d:
            out = ["estimate", self.model, "-o", "."] + (["--trial", self.trial] if self.trial else [])
        else:
            out = ["estimate", self.model, self.motion, "-o", "."]
        if self.measured:
            out += ["--measured", self.measured]
        for k, v in self.options:
            if k in SWITCH_OPTIONS:
                out.append(SWITCH_OPTIONS[k])
            else:
                out.append(f"{VALUE_OPTIONS[k]}={v}")
        return out


@dataclass(frozen=True)
class BatchResult:
    """The table of a batch: one row (a dict) per trial, in the order of the manifest."""

    columns: tuple
    rows: tuple
    path: str = ""  #: the ``trials.csv`` written
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.rows)

    def counts(self) -> dict:
        """``{"done": n, "failed": n, "skipped": n}`` (this run's statuses)."""
        return {s: sum(r["status"] == s for r in self.rows) for s in STATUSES}

    def failed(self) -> list[dict]:
        """Rows whose result is a failure (this run's or a recorded one)."""
        return [r for r in self.rows if r["result"] == "failed"]

    def column(self, name: str) -> list:
        return [r.get(name) for r in self.rows]

    def to_pandas(self):
        """The rows as a pandas DataFrame (``pip install "cfmest[pandas]"``: a one-line
        :class:`~cfmest.extras.MissingExtraError` without it)."""
        from ..osim.frames import pandas

        pd = pandas("BatchResult.to_pandas")
        return pd.DataFrame([{c: r.get(c) for c in self.columns} for r in self.rows], columns=list(self.columns))


# ---------------------------------------------------------------------- reading trials
def read_manifest(path, options: dict | None = None) -> tuple[Trial, ...]:
    """The trials of a CSV manifest.

    The header names the columns: ``model`` and ``motion`` (required), ``measured`` and
    ``name`` (optional; ``name`` defaults to the motion's stem), and any of :data:`OPTIONS`
    (``-`` or ``_``, e.g. ``ground-height``), whose non-empty cells override ``options``
    for that row. Paths are relative to the manifest's folder. Blank lines and lines
    starting with ``#`` are ignored.

    Raises:
        InputError: Naming the manifest and the line: unknown or missing column, wrong number
            of cells, empty model or motion, a bad option value, two trials with one output name.
    """
    mpath = Path(path)
    if not mpath.is_file():
        raise InputError("manifest not found" if not mpath.exists() else "the manifest is not a file", mpath)
    try:
        text = mpath.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeError) as exc:
        raise InputError(f"cannot read the manifest ({exc})", mpath) from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError("the manifest is empty (expected a header row 'model,motion')", mpath)
    rows = []
    for lineno, cells in zip((n for n, _ in lines), csv.reader(ln for _, ln in lines)):
        rows.append((lineno, [c.strip() for c in cells]))
    hline, header = rows[0]
    cols = [_column(h) for h in header]
    allowed = TRIAL_COLUMNS + OPTIONS
    for c, h in zip(cols, header):
        if c not in allowed:
            raise InputError(f"unknown column {h!r} (columns: {', '.join(allowed)})", mpath, hline)
    dup = sorted({c for c in cols if cols.count(c) > 1})
    if dup:
        raise InputError(f"column {dup[0]!r} appears more than once", mpath, hline)
    missing = [c for c in ("model", "motion") if c not in cols]
    if missing:
        raise InputError(f"no {' and no '.join(repr(c) for c in missing)} column (header: {','.join(header)})",
                         mpath, hline)
    base = mpath.resolve().parent
    batch = _batch_options(options)
    trials = []
    for lineno, cells in rows[1:]:
        if len(cells) != len(cols):
            raise InputError(f"{len(cells)} cells for {len(cols)} columns", mpath, lineno)
        d = dict(zip(cols, cells))
        if not d["model"]:
            raise InputError("empty 'model' cell", mpath, lineno)
        model = _abs(d["model"], base)
        opts = dict(batch)
        for k in OPTIONS:
            if d.get(k, ""):
                opts[k] = _option_value(k, d[k], base, mpath, lineno)
        # an empty cell keeps the batch's value; a switch's "false" turns it off for the row
        measured = _abs(d["measured"], base) if d.get("measured") else None
        if Path(model).suffix.lower() == ".b3d" or Path(model).is_dir():  # its own trials: 'motion' names one, or all
            trials += _own_trials(model, d["motion"] or None, d.get("name") or "", measured, _canonical(opts),
                                  (str(mpath), lineno))
            continue
        if not d["motion"]:
            raise InputError("empty 'motion' cell", mpath, lineno)
        motion = _abs(d["motion"], base)
        name = d.get("name") or Path(motion).stem
        trials.append(Trial(name=_check_name(name, mpath, lineno), model=model, motion=motion, measured=measured,
                            options=_canonical(opts), where=(str(mpath), lineno)))
    if not trials:
        raise InputError("the manifest has a header but no trial", mpath)
    _check_trials(trials, mpath)
    return tuple(trials)


def _own_trials(source: str, trial: str | None, name: str, measured: str | None, options: tuple,
                where: tuple) -> list[Trial]:
    """The trials of a ``.b3d`` file or an OpenCap session folder (every one, or the one named ``trial``), named
    ``name/<trial>`` (``name`` empty: ``<trial>``; with ``trial`` given, ``name`` itself when given)."""
    from .job import b3d_jobs, session_jobs

    line = where[1] if len(where) > 1 else None
    if measured and trial is None:
        raise InputError("a 'measured' cell compares one trial: name it in the 'motion' cell", where[0], line)
    if Path(source).suffix.lower() == ".b3d":
        if measured:
            raise InputError("--measured does not apply to a .b3d file (its own ground forces are compared)",
                             where[0], line)
        pairs: list[tuple[str, Any, str | None]] = [(str(j.trial), source, str(j.trial))
                                                    for j in b3d_jobs(source, ".", trial=trial)]
    else:
        _, jobs = session_jobs(source, ".", trial=trial)
        pairs = [(j.name, j.motion, None) for j in jobs]
        source = jobs[0].model
    out = []
    for tname, motion, b3d_trial in pairs:
        full = name if (name and trial is not None) else "/".join(x for x in (name, tname) if x)
        out.append(Trial(name=_check_name(full, where[0], line), model=source, motion=motion, measured=measured,
                         options=options, where=where, trial=b3d_trial))
    return out


def discover(root, models: str = "*/*.osim", motions: str = "*.mot", measured: str | None = None,
             options: dict | None = None) -> tuple[Trial, ...]:
    """The trials of a folder of subjects: one model per subject folder, many motions.

    A ``.b3d`` file or an OpenCap session folder that ``models`` matches (e.g. ``*/*.b3d``, or ``*``
    for a folder of sessions) brings its own trials, named ``<its path relative to root, less a
    .b3d suffix>/<trial>``.

    Args:
        root: the dataset folder.
        models: glob, relative to ``root``, of the models (one per folder).
        motions: glob, relative to each model's folder, of its motions (e.g. ``IK/*.mot``).
        measured: name of each motion's measured loads, relative to the motion's folder, with
            ``{trial}`` for the motion's file name less the literal tail of ``motions`` after its
            last ``*`` (``*_ik.mot`` and ``{trial}_grf.xml``: ``walk1_ik.mot`` → ``walk1_grf.xml``)
            and ``{stem}`` for the motion's stem. A motion without that file has no comparison
            (its ``measured`` cell is empty).
        options: the ``cfmest estimate`` options of every trial.

    Trial names are ``<model folder relative to root>/<motion path relative to it, less its suffix>``.

    Raises:
        InputError: When nothing matches, or a folder holds two models.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("the dataset folder does not exist" if not root.exists() else "not a folder", root)
    from .opencap import is_session

    matched = sorted(root.glob(models))
    found = [p for p in matched if p.is_file() and p.suffix.lower() != ".b3d"]
    own = [p for p in matched if (p.is_file() and p.suffix.lower() == ".b3d") or (p.is_dir() and is_session(p))]
    if not found and not own:
        raise InputError(f"no model matches {models!r}", root)
    batch = _batch_options(options)
    opts = _canonical(batch)
    trials = []
    for p in own:
        rel = p.relative_to(root)
        trials += _own_trials(str(p.resolve()), None, (rel.with_suffix("") if p.is_file() else rel).as_posix(), None,
                              opts, (str(root), None))
    by_folder: dict[Path, list[Path]] = {}
    for p in found:
        by_folder.setdefault(p.parent, []).append(p)
    for folder, ms in by_folder.items():
        if len(ms) > 1:
            raise InputError(f"{len(ms)} models match {models!r} in one folder ({', '.join(m.name for m in ms)}): "
                             "one model per subject folder (narrow the glob)", folder)
    tail = motions.rsplit("*", 1)[-1] if "*" in motions else ""
    for folder, (model,) in sorted(by_folder.items()):
        for mot in sorted(p for p in folder.glob(motions) if p.is_file() and p != model):
            rel = mot.relative_to(folder)
            sub = folder.relative_to(root).as_posix()
            name = "/".join(x for x in (sub if sub != "." else "", rel.with_suffix("").as_posix()) if x)
            meas = None
            if measured:
                trial = mot.name[: len(mot.name) - len(tail)] if tail and mot.name.endswith(tail) else mot.stem
                cand = mot.parent / measured.format(trial=trial, stem=mot.stem)
                meas = str(cand.resolve()) if cand.is_file() else None
            trials.append(Trial(name=_check_name(name, root, None), model=str(model.resolve()),
                                motion=str(mot.resolve()), measured=meas, options=opts, where=(str(root), None)))
    if not trials:
        raise InputError(f"models match {models!r} but no motion matches {motions!r} beside them", root)
    _check_trials(trials, root)
    return tuple(trials)


def _column(h: str) -> str:
    return h.strip().lower().replace("-", "_")


def _abs(p: str, base: Path) -> str:
    q = Path(p).expanduser()
    return str(q if q.is_absolute() else (base / q))


def _option_value(k: str, v, base: Path, where=None, line=None):
    """An option's value: switches parsed, file-valued options made absolute."""
    if k in SWITCH_OPTIONS:
        if isinstance(v, bool):
            return v
        s = str(v).strip().lower()
        if s in _TRUE:
            return True
        if s in _FALSE:
            return False
        raise InputError(f"{k}: {v!r} is not true or false", where, line)
    v = str(v).strip()
    if k == "exo" or (k == "weights" and v.lower().endswith(".json")):
        return _abs(v, base)
    return v


def _batch_options(options: dict | None) -> dict:
    """Options for every trial (names of :data:`OPTIONS`, ``-`` or ``_``), paths relative to the current folder."""
    out = {}
    for k, v in (options or {}).items():
        c = _column(k)
        if c not in OPTIONS:
            raise InputError(f"unknown option {k!r} (options: {', '.join(OPTIONS)})")
        if v is not None:
            out[c] = _option_value(c, v, Path.cwd())
    return out


def _canonical(opts: dict) -> tuple:
    """Sorted ``(option, text)`` pairs; switches that are off and unset options left out."""
    return tuple(sorted((k, "true" if v is True else str(v)) for k, v in opts.items()
                        if v is not None and v is not False))


def _check_name(name: str, where, line) -> str:
    parts = name.replace("\\", "/").split("/")
    if not name or name.startswith("/") or any(p in ("", ".", "..") or p.startswith(".") for p in parts):
        raise InputError(f"output name {name!r} must be a relative path without empty, '.', '..' or hidden parts",
                         where, line)
    return "/".join(parts)


def _check_trials(trials: list[Trial], where) -> None:
    seen: dict[str, Trial] = {}
    names = {t.name for t in trials}
    for t in trials:
        if t.name in seen:
            a, b = seen[t.name].where[1:] or (None,), t.where[1:] or (None,)
            lines = f" (lines {a[0]} and {b[0]})" if a[0] and b[0] else ""
            raise InputError(f"two trials have the output name {t.name!r}{lines}: give a 'name' column", where,
                             b[0] if b else None)
        seen[t.name] = t
        for i in range(1, t.name.count("/") + 1):  # "a" and "a/b" cannot both be trial folders
            parent = t.name.rsplit("/", i)[0]
            if parent in names:
                raise InputError(f"output name {t.name!r} lies inside trial {parent!r}", where,
                                 t.where[1] if t.where else None)
        if t.name in ("trials.csv", "trials.parquet", "trials.png", "timings.csv"):
            raise InputError(f"output name {t.name!r} is reserved for the batch's own files", where)
    for args in {t.options: t for t in trials}.values():  # check each set of options once
        estimate_namespace(args)


# ---------------------------------------------------------------------- options → estimate settings
_PARSER = None


def estimate_namespace(trial: Trial):
    """The parsed ``cfmest estimate`` arguments of a trial: the same validation and defaults.

    Raises:
        InputError: ``cfmest estimate``'s own message, naming the manifest line.
    """
    global _PARSER
    import argparse
    import contextlib

    from .options import estimate_parser

    if _PARSER is None:
        _PARSER = estimate_parser()
    err = io.StringIO()
    where, line = (trial.where + (None, None))[:2] if trial.where else (None, None)
    try:
        with contextlib.redirect_stderr(err):
            ns = _PARSER.parse_args(trial.argv()[1:])  # after the command's name
    except SystemExit:
        msg = (err.getvalue().strip().splitlines() or ["bad option"])[-1]
        msg = msg.split("error: ", 1)[-1]
        raise InputError(f"trial {trial.name!r}: {msg}", where, line) from None
    assert isinstance(ns, argparse.Namespace)
    ns.output = None
    return ns


# ---------------------------------------------------------------------- keys and records
def file_digest(path) -> str:
    """``sha256`` of a file's contents (``"missing"`` when it cannot be read)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(_CHUNK), b""):
                h.update(chunk)
    except OSError:
        return "missing"
    return h.hexdigest()


def _loads_files(path: str) -> list[str]:
    """An ExternalLoads document's data file (the measured numbers live there)."""
    if not path.lower().endswith(".xml"):
        return []
    try:
        from ..osim.loads import read_external_loads

        datafile = read_external_loads(path).datafile
    except (CfmestError, OSError, ValueError):
        return []
    if not datafile:
        return []
    folder = Path(os.path.abspath(path)).parent
    cands = [Path(datafile), Path(datafile.replace("\\", "/"))]
    resolved = [c if c.is_absolute() else folder / c for c in cands]
    return [str(next((r for r in resolved if r.is_file()), resolved[0]))]


def trial_key(trial: Trial, digests: dict | None = None) -> str:
    """The trial's key: ``sha256`` of the cfmest version, its name, its input files' contents and its options.

    ``digests`` caches file digests by path (a model shared by many trials is read once).
    """
    from .. import __version__

    digests = {} if digests is None else digests

    def d(p):
        if p not in digests:
            digests[p] = file_digest(p)
        return digests[p]

    files = {"model": d(trial.model), "motion": d(trial.motion)}
    if trial.trial is not None:
        files["trial"] = trial.trial  # a .b3d file's trial
    if trial.measured:
        files["measured"] = d(trial.measured)
        for i, p in enumerate(_loads_files(trial.measured)):
            files[f"measured_data{i}"] = d(p)
    for k in ("exo", "weights"):
        v = trial.option(k)
        if v and (k == "exo" or v.lower().endswith(".json")):
            files[k] = d(v)
    options = {k: (Path(v).name if k in files else v) for k, v in trial.options}
    payload = json.dumps({"cfmest": __version__, "name": trial.name, "files": files, "options": options},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def read_record(folder) -> dict | None:
    """A trial folder's ``batch_record.json``, or None."""
    try:
        d = json.loads((Path(folder) / RECORD).read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and "key" in d and "row" in d else None


def model_key(trial: Trial, digests: dict | None = None) -> str:
    """Key of a trial's converted model: its file's contents, ``--feet`` and the cfmest version."""
    from .. import __version__

    digests = {} if digests is None else digests
    if trial.model not in digests:
        digests[trial.model] = file_digest(trial.model)
    payload = json.dumps([__version__, digests[trial.model], Path(trial.model).suffix.lower(),
                          trial.option("feet")])
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


# ---------------------------------------------------------------------- worker side
@dataclass(frozen=True)
class ModelRef:
    """How a worker gets a trial's model: the converted URDF in the batch's cache, or the file itself."""

    source: str  #: the model file of the manifest
    urdf: str  #: what to load (the cached conversion of an .osim, else ``source``)
    key: str
    error: str = ""  #: the conversion's one-line error (every trial of this model fails with it)


_LOCAL = threading.local()  # per worker thread: a model is mutable state (its pinocchio Data)
_PLOT_LOCK = threading.Lock()  # matplotlib's pyplot is not thread-safe
#: models kept per worker thread (trials are submitted grouped by model)
MODELS_PER_WORKER = 2


def convert_model(source: str, feet: str | None, dest: str) -> str:
    """Convert an ``.osim`` once into ``dest/model.urdf`` (+ sidecar), atomically; returns "" or the error.

    Runs on a worker; a folder already there (an earlier batch, a concurrent worker) is kept.
    """
    import shutil
    import tempfile
    import warnings

    dest_p = Path(dest)
    if (dest_p / "model.urdf").is_file():
        return ""
    dest_p.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest_p.name}.", dir=dest_p.parent))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the trials' own loading repeats nothing; their warnings are theirs
            from ..model.convert import write_urdf
            from ..model.model import Model

            write_urdf(source, tmp / "model.urdf", feet=feet)
            Model.from_urdf(tmp / "model.urdf")  # the worker's load must succeed
        os.chmod(tmp, 0o755)  # mkdtemp's folder is private; the cache serves every worker
        try:
            tmp.rename(dest_p)
        except OSError:
            if not (dest_p / "model.urdf").is_file():
                raise
        return ""
    except CfmestError as exc:
        return _error_line(exc, source)
    except Exception as exc:  # noqa: BLE001 - reported per trial
        return _error_line(exc, source)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _load_model(ref: ModelRef, feet: str | None):
    """A trial's model (without ``--exo``: the trial job merges it), from this thread's cache."""
    from ..model.model import Model
    from .job import load_model

    cache = getattr(_LOCAL, "models", None)
    if cache is None:
        cache = _LOCAL.models = {}
    k = ref.key
    if k in cache:
        cache[k] = cache.pop(k)  # most recently used last
        return cache[k]
    if ref.error:
        raise InputError(ref.error)
    if ref.urdf != ref.source:  # the cached conversion of an .osim
        model = Model.from_urdf(ref.urdf)
        model.source = ref.source  # reports and errors name the user's model, as cfmest estimate does
        model.require_feet()
    else:
        model = load_model(ref.source, feet)
    while len(cache) >= MODELS_PER_WORKER:
        cache.pop(next(iter(cache)))
    cache[k] = model
    return model


def _warm_before_workers(models: list) -> None:
    """Compile (or load) the compiled steps once in this process before the workers start their
    trials (:func:`cfmest.app.warmup.warm_up`, on the first model that loads): on a cold cache the
    workers then load the disk cache instead of each compiling the same code at once. A model that
    does not load is left to its trials, which report it."""
    from .warmup import warm_up

    for ref, feet in models:  # (ModelRef, --feet)
        try:
            model = _load_model(ref, feet)
        except Exception:  # noqa: BLE001 - the trial reports it
            continue
        warm_up(model)
        return


def _rss_mb() -> float:
    """This process's resident memory now (MB; Linux /proc, else the peak from getrusage)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def run_trial(trial: Trial, key: str, out: str, ref: ModelRef) -> tuple[dict, dict]:
    """Compute one trial and publish its folder ``out/<name>``; returns ``(row, timing)``.

    Never raises for a trial's own failure (bad file, refused model...): its row says
    ``failed`` and the folder holds only its record. KeyboardInterrupt propagates, after
    the staging folder is removed.
    """
    import shutil
    import tempfile
    import warnings

    t0 = _time.perf_counter()
    out_p = Path(out)
    tmp_root = out_p / WORK / "tmp"
    tmp_root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f"{key[:16]}.{os.getpid()}.", dir=tmp_root))  # trial and worker
    folder = staging / "trial"
    row = _base_row(trial)
    caught: list = []
    phases: dict = {}
    try:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                row.update(_compute(trial, ref, folder, phases))
            row["status"] = row["result"] = "done"
        except CfmestError as exc:
            row["status"] = row["result"] = "failed"
            row["error"] = _error_line(exc)
        except OSError as exc:
            row["status"] = row["result"] = "failed"
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            row["error"] = _one_line(where + str(exc.strerror or exc))
        except Exception as exc:  # noqa: BLE001 - a bug, reported as cfmest estimate would
            row["status"] = row["result"] = "failed"
            row["error"] = _one_line(f"internal error: {type(exc).__name__}: {exc}")
        msgs = [_one_line(str(w.message)) for w in caught]
        row["warnings"] = len(msgs)
        if row["status"] == "failed":
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
        record = {"key": key, "row": row, "warnings": msgs, "argv": trial.argv()[1:]}
        from ..osim.storage import atomic_write_text, record_outputs

        atomic_write_text(folder / RECORD, json.dumps(record, indent=1, allow_nan=False) + "\n")
        record_outputs(folder, [RECORD])  # the folder's ledger: every file in it is cfmest's
        try:
            _publish(folder, out_p / trial.name, staging, trial_inputs(trial))
        except InputError as exc:  # its folder was taken meanwhile: nothing replaced, the trial fails
            row.update(status="failed", result="failed", error=_error_line(exc))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    timing = {"name": trial.name, "result": row["result"], "seconds": _time.perf_counter() - t0, **phases,
              "worker": f"{_host()}:{os.getpid()}", "rss_mb": _rss_mb(), "finished_unix": _time.time()}
    return row, timing


def trial_job(trial: Trial, folder) -> TrialJob:
    """The :class:`~cfmest.app.job.TrialJob` of a batch trial, its files written into ``folder``: the options
    as ``cfmest estimate`` parses them (:func:`estimate_namespace`), the summary's command its ``argv``."""
    from .job import EstimateOptions, TrialJob

    ns = estimate_namespace(trial)
    return TrialJob(trial.model, None if trial.is_b3d else trial.motion, str(folder), trial.measured,
                    trial=trial.trial, options=EstimateOptions.from_namespace(ns), argv=("cfmest", *trial.argv()))


def _compute(trial: Trial, ref: ModelRef, folder: Path, phases: dict) -> dict:
    """One trial's job (:func:`cfmest.app.job.compute_job` and :func:`~cfmest.app.job.write_job`), its model from
    this worker's cache; ``phases`` gets its :class:`~cfmest.app.pipeline.StageTimes` and ``files_s`` (writing)."""
    from dataclasses import asdict

    from .job import compute_job, write_job

    job = trial_job(trial, folder)
    result = compute_job(job, model=lambda: _load_model(ref, job.options.feet))  # the motion is read first
    t = _time.perf_counter()
    if job.options.plots:
        with _PLOT_LOCK:
            paths = write_job(result)
    else:
        paths = write_job(result)
    phases.update(asdict(result.run.timings), files_s=_time.perf_counter() - t)
    summ = next(p for p in paths if p.name.endswith("_summary.json"))
    return summary_row(json.loads(summ.read_text()))


def _publish(folder: Path, dest: Path, staging: Path, inputs=()) -> None:
    """Rename a finished trial folder into place. A folder already there is replaced only if cfmest made
    it (:func:`cfmest.osim.storage.foreign_content`: only files cfmest wrote, unchanged, none of ``inputs``):
    it is moved aside into ``staging`` first, and removed with it.

    Raises:
        InputError: When the folder there is not cfmest's (nothing is moved or removed).
    """
    from ..osim.storage import foreign_content

    dest.parent.mkdir(parents=True, exist_ok=True)
    if dest.exists() or dest.is_symlink():
        why = foreign_content(dest, inputs)
        if why:
            raise InputError(f"the trial's folder was not replaced: {why}; cfmest replaces only a trial folder it "
                             "made", dest)
        dest.rename(staging / "previous")
    folder.rename(dest)


def _host() -> str:
    import socket

    return socket.gethostname()


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _error_line(exc, path=None) -> str:
    if isinstance(exc, InputError) and exc.path is None and path:
        exc = type(exc)(exc.message, path, exc.line)
    if isinstance(exc, CfmestError):
        return _one_line(str(exc))
    where = f"{path}: " if path else ""
    return _one_line(f"{where}internal error: {type(exc).__name__}: {exc}")


# ---------------------------------------------------------------------- rows
SIDES_TOTAL = ("left", "right", "total")
COMPONENTS = ("AP", "vertical", "ML")
METRICS = (("rmse", "rmse_N"), ("rrmse", "rrmse_pct"), ("r", "r"))


def _base_row(trial: Trial) -> dict:
    return {"name": trial.name, "model": trial.model, "motion": trial.motion, "measured": trial.measured or "",
            "status": "", "result": "", "error": "", "warnings": 0}


def summary_row(s: dict) -> dict:
    """The table's columns of one trial from its ``<stem>_summary.json``."""
    from .flags import FLAGS
    from ..method.support import Support

    tr = s.get("time_range_s") or [None, None]
    row = {"frames": s["frames"], "t_start_s": tr[0], "t_end_s": tr[1], "mass_kg": s["model"]["mass_kg"]}
    for st in Support:
        row[f"frames_{st.label}"] = s["support_frames"].get(st.label, 0)
    row["frames_projected"] = s["projected_frames"]
    for f in FLAGS:
        row[f"flag_{f}"] = s["flags"].get(f, 0)
    row["ground_height_m"] = s["ground"].get("height_m")
    row["ground_chosen"] = s["ground"].get("chosen")
    v = s.get("validation_raw")
    if v:
        row["compared_frames"] = v.get("n_frames")
        for side in SIDES_TOTAL:
            comps = v["total"] if side == "total" else v["feet"].get(side, {}).get("components", {})
            for c in COMPONENTS:
                for key, col in METRICS:
                    row[f"{side}_{c}_{col}"] = (comps.get(c) or {}).get(key)
            if side != "total":
                row[f"{side}_cop_mm"] = (v["feet"].get(side, {}).get("cop") or {}).get("mean_mm")
    return row


def _columns(rows) -> tuple:
    cols = list(_base_row(Trial("x", "", "")))
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return tuple(cols)


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if v == v and v not in (float("inf"), float("-inf")) else ""
    return str(v)


def table_csv(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def read_table(path) -> list[dict]:
    """A ``trials.csv`` back as a list of dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------- executors
class WorkerLost(CfmestError):
    """The process computing a call died (killed, out of memory, a crash) once in the shared pool and once
    alone in a fresh one: the call fails, the batch goes on."""


def _worker_init(parent: int | None = None) -> None:
    """Process-pool worker start.

    * Ctrl-C is the parent's (it cancels the trials not started and lets the running ones finish,
      each published whole), so a worker ignores SIGINT.
    * A worker dies with its parent: on Linux the kernel sends it SIGKILL when the parent dies
      (``prctl(PR_SET_PDEATHSIG)``); elsewhere, and as a fallback, a thread checks the parent's pid
      every second and ends the worker when it has changed (the parent is gone).
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is None:
        return
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os.kill(os.getpid(), getattr(signal, "SIGKILL", signal.SIGTERM))
    threading.Thread(target=_watch_parent, args=(parent,), name="cfmest-parent-watch", daemon=True).start()


def _watch_parent(parent: int, every_s: float = 1.0) -> None:
    import signal

    while os.getppid() == parent:
        _time.sleep(every_s)
    os.kill(os.getpid(), getattr(signal, "SIGKILL", signal.SIGTERM))  # at once: no cleanup that could wait for the lost parent


class _Engine:
    """Where the calls run: in this process, a process pool (``jobs``), or a Dask cluster.

    :meth:`run` yields ``(index, result, exception)`` per call as they finish. The process pool
    keeps at most ``jobs`` calls in flight (so nothing waits queued in it: Ctrl-C finds only running
    calls) and survives a lost worker (:meth:`_pooled`).
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None, local_cluster: bool = False):
        self.jobs = max(1, jobs)
        self.client = self.cluster = None
        self.executor: Any = None
        self.pool: Any = None  #: the process pool (mode 'pool'), made anew when a worker dies
        self.mode = "serial"
        if scheduler or local_cluster:
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                raise InputError("a Dask cluster needs the dask extra: pip install 'cfmest[dask]'") from None
            if scheduler:
                self.client = Client(scheduler, set_as_default=False)
                self.describe = f"Dask scheduler {scheduler}"
            else:
                import logging

                logging.getLogger("distributed").setLevel(logging.ERROR)
                self.cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=logging.ERROR)
                self.client = Client(self.cluster, set_as_default=False)
                self.describe = f"Dask LocalCluster of {self.jobs} workers"
            self.executor = self.client.get_executor(pure=False)
            self.mode = "dask"
        elif jobs > 1:
            import multiprocessing as mp

            self.mode = "pool"
            self.describe = f"{jobs} processes"
            self._others = {p.pid for p in mp.active_children()}  # children that are not this engine's workers
        else:
            self.describe = "serial"

    @property
    def serial(self) -> bool:
        return self.mode == "serial"

    def run(self, fn, calls: list):
        """Run ``fn(*args)`` for each ``args`` of ``calls``; yield ``(index, result, exception)`` as each finishes.

        A call's exception is yielded, not raised. KeyboardInterrupt (Ctrl-C): no further call starts;
        the running ones finish and are yielded (a second Ctrl-C stops them at once), then it is raised.
        """
        if self.mode == "serial":
            for i, args in enumerate(calls):
                try:
                    value = fn(*args)
                except Exception as exc:  # noqa: BLE001 - the caller reports it
                    yield i, None, exc
                    continue
                yield i, value, None
        elif self.mode == "dask":
            import concurrent.futures as cf

            futures = {self.executor.submit(fn, *args): i for i, args in enumerate(calls)}
            for f in cf.as_completed(futures):
                yield (futures[f], *_outcome(f))
        else:
            yield from self._pooled(fn, calls)

    def _new_pool(self, workers: int):
        import concurrent.futures as cf
        import multiprocessing as mp

        return cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                      initargs=(os.getpid(),))

    def _pooled(self, fn, calls: list):
        """The process pool's loop. When a worker dies (``BrokenProcessPool``: every call in flight fails with
        it), the broken pool is shut down and a fresh one takes the calls not yet started; each call that was
        in flight is run again once, alone in a fresh pool of one worker, so that a call that kills its worker
        fails by itself (:class:`WorkerLost`) and no other call with it."""
        import concurrent.futures as cf
        from collections import deque
        from concurrent.futures.process import BrokenProcessPool

        queue: deque[int] = deque(range(len(calls)))
        inflight: dict[Any, int] = {}
        suspects: list[int] = []
        try:
            while queue or inflight:
                if self.pool is None:
                    self.pool = self._new_pool(self.jobs)
                while queue and len(inflight) < self.jobs:
                    i = queue.popleft()
                    inflight[self.pool.submit(fn, *calls[i])] = i
                done, _ = cf.wait(list(inflight), return_when=cf.FIRST_COMPLETED)
                if not any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                    for f in done:
                        yield (inflight.pop(f), *_outcome(f))
                    continue
                self.pool.shutdown(wait=True)  # the broken pool's workers are all gone now
                self.pool = None
                for f in list(inflight):
                    i = inflight.pop(f)
                    if isinstance(f.exception(), BrokenProcessPool):
                        suspects.append(i)
                    else:  # finished before the worker was lost
                        yield (i, *_outcome(f))
            for i in suspects:
                self.pool = self._new_pool(1)
                f = self.pool.submit(fn, *calls[i])
                inflight[f] = i
                cf.wait([f])
                self.pool.shutdown(wait=True)
                self.pool = None
                del inflight[f]
                if isinstance(f.exception(), BrokenProcessPool):
                    yield i, None, WorkerLost("the worker process died while computing it, twice (killed, out of "
                                              "memory or a crash); the other trials are not affected")
                else:
                    yield (i, *_outcome(f))
        except KeyboardInterrupt:
            if self.pool is not None:
                self.pool.shutdown(wait=False, cancel_futures=True)
                try:
                    for f in cf.as_completed(list(inflight)):  # the running calls finish (published whole)
                        if not isinstance(f.exception(), BrokenProcessPool):
                            yield (inflight[f], *_outcome(f))
                except KeyboardInterrupt:  # a second Ctrl-C: stop them now
                    self._kill_workers()
            raise

    def _kill_workers(self) -> None:
        import multiprocessing as mp

        for p in mp.active_children():
            if p.pid not in self._others:
                p.kill()

    def close(self, cancel: bool = False):
        try:
            if self.mode == "dask":
                self.executor.shutdown(wait=not cancel)  # Dask: cancels what is left
            elif self.pool is not None:
                try:  # the running calls finish (at most jobs: nothing else is in the pool)
                    self.pool.shutdown(wait=True, cancel_futures=cancel)
                except KeyboardInterrupt:  # Ctrl-C while waiting: stop them now
                    self._kill_workers()
                    self.pool.shutdown(wait=True, cancel_futures=True)
                self.pool = None
        finally:
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def _outcome(f) -> tuple:
    """``(result, None)`` or ``(None, exception)`` of a finished future."""
    exc = f.exception()
    return (None, exc) if exc is not None else (f.result(), None)


# ---------------------------------------------------------------------- the batch
def run_batch(trials, out, *, jobs: int = 1, scheduler: str | None = None, local_cluster: bool = False,
              options: dict | None = None, parquet: bool = False, retry_failed: bool = False,
              progress: bool = False, figure: bool | None = None) -> BatchResult:
    """Run a batch; returns its table (also written to ``out/trials.csv``).

    Args:
        trials: a manifest path (:func:`read_manifest`, with ``options``), or :class:`Trial`\\ s.
        out: output folder; one folder per trial below it.
        jobs: worker processes on this machine (``1``: in this process); with
            ``local_cluster`` the number of Dask workers.
        scheduler: address of a Dask scheduler (``tcp://host:8786``) to run the trials on.
        local_cluster: run on a Dask ``LocalCluster`` of ``jobs`` workers.
        options: ``cfmest estimate`` options of every trial (names of :data:`OPTIONS`), e.g.
            ``{"no_plots": True, "weights": "1,2.1,0.1"}``.
        parquet: also write ``out/trials.parquet`` (needs pyarrow).
        retry_failed: compute again trials whose recorded result is a failure.
        progress: a progress bar over trials on stderr (on a terminal).
        figure: write the dataset figure ``out/trials.png`` (default: unless ``no_plots``).

    A lost worker process fails (after one retry alone) its own trial only; ``trials.csv`` is always
    written, also on Ctrl-C (then the trials not run have status ``cancelled``).

    Raises:
        InputError: bad manifest, options or output folder, or an output that would replace an input or a
            file or folder cfmest did not make (:func:`check_batch_output`; before any trial runs).
        KeyboardInterrupt: on Ctrl-C, once the running trials have finished (a second Ctrl-C stops them) and
            ``trials.csv`` is written; no trial not started is run; finished trials keep their folders (a
            rerun resumes).
    """
    import shutil

    from ..osim.storage import atomic_write_text, prepare_output_folder, record_outputs

    t_start = _time.perf_counter()
    manifest = None
    if isinstance(trials, (str, os.PathLike)):
        manifest = os.fspath(trials)
        trials = read_manifest(trials, options)
    else:
        trials = tuple(trials)
        if options:
            extra = _batch_options(options)
            trials = tuple(Trial(t.name, t.model, t.motion, t.measured, _canonical({**extra, **dict(t.options)}),
                                 t.where, t.trial) for t in trials)
        _check_trials(list(trials), None)
    if not trials:
        raise InputError("no trial to run")
    if jobs < 1:
        raise InputError(f"jobs = {jobs}: at least 1")
    if parquet:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise InputError("writing trials.parquet needs pyarrow: pip install pyarrow") from None
    out = Path(out).resolve()
    if figure is None:
        figure = not any(t.option("no_plots") for t in trials)
    digests: dict = {}
    keys = {t.name: trial_key(t, digests) for t in trials}
    rows: dict[str, dict] = {}
    todo = []
    for t in trials:
        rec = read_record(out / t.name)
        if rec is not None and rec["key"] == keys[t.name] and (rec["row"].get("result") == "done" or not retry_failed):
            rows[t.name] = {**rec["row"], "status": "skipped"}
        else:
            todo.append(t)
    own = ["trials.csv", *(["timings.csv"] if todo else []), *(["trials.parquet"] if parquet else []),
           *(["trials.png"] if figure else [])]
    check_batch_output(out, trials, todo, own, extra_inputs=[manifest] if manifest else [])
    prepare_output_folder(out)
    shutil.rmtree(out / WORK / "tmp", ignore_errors=True)  # a killed run's staging folders
    bar = _Bar(len(trials), progress)
    bar.count(rows.values())
    timings: list[dict] = []
    interrupted = False
    if todo:
        engine = _Engine(jobs, scheduler, local_cluster)
        try:
            refs = _models(engine, todo, out, digests)
            order = sorted(range(len(todo)), key=lambda i: (refs[todo[i].name].key, i))  # a worker's model stays warm
            calls = [(todo[i], keys[todo[i].name], str(out), refs[todo[i].name]) for i in order]
            if engine.mode == "pool" or local_cluster:  # workers on this machine: they load what the parent compiles
                _warm_before_workers([(refs[t.name], t.option("feet")) for t in todo])

            def record(j, value, exc):
                t = calls[j][0]
                if exc is None:
                    row, timing = value
                else:  # the call itself failed (a lost worker, a Dask error): this trial only
                    row = {**_base_row(t), "status": "failed", "result": "failed", "error": _error_line(exc)}
                    timing = {"name": t.name, "result": "failed", "finished_unix": _time.time()}
                rows[t.name] = row
                timings.append(timing)
                bar.count([row])

            results = engine.run(run_trial, calls)
            try:
                for item in results:
                    record(*item)
            except KeyboardInterrupt:  # the engine stops starting trials; those running finish and are recorded
                interrupted = True
                for item in _after_interrupt(results):
                    record(*item)
        except KeyboardInterrupt:
            interrupted = True
            engine.close(cancel=True)
        except BaseException:
            bar.close()
            engine.close(cancel=True)
            shutil.rmtree(out / WORK / "tmp", ignore_errors=True)
            raise
        else:
            engine.close(cancel=interrupted)
    bar.close()
    shutil.rmtree(out / WORK / "tmp", ignore_errors=True)
    for t in trials:
        if t.name not in rows:
            rows[t.name] = {**_base_row(t), "status": "cancelled",
                            "error": "not run: the batch was interrupted (Ctrl-C) before this trial finished"}
    ordered = tuple(rows[t.name] for t in trials)
    columns = _columns(ordered)
    written = ["trials.csv"]
    atomic_write_text(out / "trials.csv", table_csv(columns, ordered))
    if timings:
        tcols = _columns_of(timings)
        atomic_write_text(out / "timings.csv", table_csv(tcols, timings))  # in the order the trials finished
        written.append("timings.csv")
    if parquet and not interrupted:
        _write_parquet(out / "trials.parquet", columns, ordered)
        written.append("trials.parquet")
    if figure and not interrupted:
        from .plots import save_figure

        save_figure(dataset_figure(columns, ordered), out / "trials.png")
        written.append("trials.png")
    record_outputs(out, written)
    if interrupted:
        raise KeyboardInterrupt
    return BatchResult(columns, ordered, str(out / "trials.csv"), _time.perf_counter() - t_start)


def _after_interrupt(results):
    """The rest of :meth:`_Engine.run`'s results after Ctrl-C: the engine is told (the KeyboardInterrupt is
    thrown in where it waits, when it was raised elsewhere) and yields the calls that were running as they
    finish; nothing more starts."""
    try:
        item = results.throw(KeyboardInterrupt())
    except (KeyboardInterrupt, StopIteration):  # the engine already knew and has finished
        return
    yield item
    try:
        yield from results
    except KeyboardInterrupt:
        return


def trial_inputs(trial: Trial) -> list[str]:
    """A trial's input files: model, motion, measured loads and their data file, exoskeleton and weights files."""
    out = [trial.model, trial.motion]
    if trial.measured:
        out += [trial.measured, *_loads_files(trial.measured)]
    for k in ("exo", "weights"):
        v = trial.option(k)
        if v and (k == "exo" or v.lower().endswith(".json")):
            out.append(v)
    return out


def check_batch_output(out: Path, trials, todo, own, extra_inputs=()) -> None:
    """The output rule for a batch (docs/outputs.md), before anything is written: the batch's own files
    ``own`` in ``out`` (:func:`cfmest.osim.storage.claim_outputs`), and each trial to compute may replace its
    folder ``out/<name>`` only if cfmest made it (:func:`cfmest.osim.storage.foreign_content`): never a folder
    holding an input or a file cfmest did not write.

    Raises:
        InputError: Naming the first path that breaks the rule.
    """
    from ..osim.storage import claim_outputs, foreign_content

    inputs = [p for t in trials for p in trial_inputs(t)] + [str(p) for p in extra_inputs]
    claim_outputs(out, own, inputs)
    for t in todo:
        dest = out / t.name
        if dest.exists() or dest.is_symlink():
            why = foreign_content(dest, inputs)
            if why:
                raise InputError(f"trial {t.name!r} would replace this folder, but {why}; cfmest replaces only a "
                                 "trial folder it made: choose another output folder or trial name", dest)


def _columns_of(rows) -> tuple:
    cols: list = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    return tuple(cols)


def _models(engine: _Engine, trials, out: Path, digests: dict) -> dict[str, ModelRef]:
    """Convert each ``.osim`` once (in parallel on the engine); the model reference of each trial."""
    calls, refs, by_key = [], {}, {}
    for t in trials:
        k = model_key(t, digests)
        if k not in by_key:
            if Path(t.model).suffix.lower() == ".osim" and not t.is_b3d:
                dest = out / WORK / "models" / k
                by_key[k] = ModelRef(t.model, str(dest / "model.urdf"), k)
                if not (dest / "model.urdf").is_file():
                    calls.append((k, (t.model, t.option("feet"), str(dest))))
            else:
                by_key[k] = ModelRef(t.model, t.model, k)
        refs[t.name] = k
    for j, err, exc in engine.run(convert_model, [args for _, args in calls]):
        k, (source, _, _) = calls[j]
        err = _error_line(exc, source) if exc is not None else err
        if err:
            by_key[k] = ModelRef(by_key[k].source, by_key[k].urdf, k, err)
    return {name: by_key[k] for name, k in refs.items()}


def _write_parquet(path: Path, columns, rows) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.tmp")
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def dataset_figure(columns, rows):
    """Each trial's vertical rRMSE per foot against the measured loads (else its support-state split)."""
    from matplotlib.figure import Figure  # no pyplot: no global backend or figure state

    names = [r["name"] for r in rows]
    n = len(rows)
    fig = Figure(figsize=(8, max(3.0, min(12.0, 0.25 * n + 1.5))))
    ax = fig.subplots()
    have = any(isinstance(r.get("left_vertical_rrmse_pct"), (int, float)) for r in rows)
    many = n > 40
    if have:
        for side, mk in (("left", "o"), ("right", "s")):
            vals = [r.get(f"{side}_vertical_rrmse_pct") for r in rows]
            pts = [(i, v) for i, v in enumerate(vals) if isinstance(v, (int, float))]
            if many:
                ax.hist([v for _, v in pts], bins=30, alpha=0.6, label=side)
            else:
                ax.plot([v for _, v in pts], [i for i, _ in pts], mk, label=side, alpha=0.8)
        ax.set_xlabel("vertical force rRMSE against measured (%)" if not many else "vertical force rRMSE (%)")
        title = "vertical force error per trial"
    else:
        labels = [c for c in columns if c.startswith("frames_") and c != "frames_projected"]
        left = [0.0] * n
        for c in labels:
            vals = [float(r.get(c) or 0) / max(float(r.get("frames") or 0), 1.0) for r in rows]
            ax.barh(range(n), vals, left=left, label=c[len("frames_"):])
            left = [a + b for a, b in zip(left, vals)]
        ax.set_xlabel("fraction of frames per support state")
        title = "support states per trial"
    failed = [i for i, r in enumerate(rows) if r.get("result") == "failed"]
    if not many:
        ax.set_yticks(range(n))
        ax.set_yticklabels([f"{nm} (failed)" if i in failed else nm for i, nm in enumerate(names)], fontsize=7)
        ax.invert_yaxis()
    ax.set_title(f"{title} ({n} trials, {len(failed)} failed)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


class _Bar:
    """Progress over trials on stderr: a one-line bar on a terminal, else a plain line every
    :data:`cfmest.app.progress.PLAIN_EVERY` seconds (and a last one)."""

    def __init__(self, total: int, enabled: bool):
        from .progress import verbosity

        try:
            tty = sys.stderr.isatty()
        except (AttributeError, ValueError):
            tty = False
        self.total, self.enabled, self.tty = total, enabled and verbosity() > 0, tty
        self.n = self.failed = self.skipped = 0
        self.t0 = self.last = _time.perf_counter()
        self.shown = False

    def count(self, rows):
        from .progress import PLAIN_EVERY, PREFIX

        for r in rows:
            self.n += 1
            self.failed += r.get("result") == "failed"
            self.skipped += r.get("status") == "skipped"
        if self.enabled and not self.tty:
            now = _time.perf_counter()
            if now - self.last >= PLAIN_EVERY or (self.n == self.total and self.shown):
                self.last, self.shown = now, True
                print(f"{PREFIX}{self.n}/{self.total} trials, {self.failed} failed, {self.skipped} skipped, "
                      f"{now - self.t0:.0f} s", file=sys.stderr, flush=True)
        elif self.enabled:
            k = int(30 * self.n / max(self.total, 1))
            el = _time.perf_counter() - self.t0
            print(f"\r[{'#' * k}{'.' * (30 - k)}] {self.n}/{self.total} trials, {self.failed} failed, "
                  f"{self.skipped} skipped, {el:.0f} s", end="", file=sys.stderr, flush=True)
            self.shown = True

    def close(self):
        if self.shown and self.tty:
            print(file=sys.stderr)
        self.shown = False


# ---------------------------------------------------------------------- command line
def add_batch_parser(subparsers) -> None:
    """The ``cfmest batch`` subcommand."""
    b = subparsers.add_parser(
        "batch", allow_abbrev=False, help="estimate many trials: a manifest or a folder of subjects, serial, -j N or on Dask",
        description="Run cfmest estimate over many trials. SOURCE is a CSV manifest (header 'model,motion' plus "
                    "optional 'measured', 'name' and option columns such as 'weights' or 'ground_height'; paths "
                    "relative to it) or a dataset folder (--models and --motions globs). Writes OUT/<name>/ per "
                    "trial (the files of cfmest estimate and batch_record.json), OUT/trials.csv (one row per trial: "
                    "status done/failed/skipped, the one-line error, frames, support states, flags, errors against "
                    "measured loads), OUT/timings.csv and the figure OUT/trials.png. Trials done before with the same "
                    "inputs and options are skipped; a failing trial never stops the others. Exit status 1 when a "
                    "trial failed. See docs/batch.md.")
    b.add_argument("source", metavar="SOURCE", help="manifest .csv or dataset folder")
    b.add_argument("-o", "--output", required=True, help="output folder")
    b.add_argument("-j", "--jobs", type=int, default=1, help="worker processes (default 1: in this process); with "
                   "--local-cluster the number of Dask workers")
    b.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster of this scheduler (tcp://host:8786; "
                   "needs the dask extra; workers must see the same files)")
    b.add_argument("--local-cluster", action="store_true", help="run on a Dask LocalCluster of -j workers")
    b.add_argument("--parquet", action="store_true", help="also write OUT/trials.parquet (needs pyarrow)")
    b.add_argument("--retry-failed", action="store_true", help="compute again the trials that failed before")
    g = b.add_argument_group("dataset folder (SOURCE a folder)")
    g.add_argument("--models", default="*/*.osim", help="glob of the models below SOURCE, one per folder "
                   "(default */*.osim)")
    g.add_argument("--motions", default="*.mot", help="glob of each model's motions, relative to its folder "
                   "(default *.mot)")
    g.add_argument("--measured-name", metavar="PATTERN", help="each motion's measured loads beside it, e.g. "
                   "'{trial}_grf.xml' ({trial}: the motion's name less the tail of --motions after its last *; "
                   "{stem}: its stem)")
    e = b.add_argument_group("options of cfmest estimate, for every trial (a manifest column overrides them)")
    for k, flag in VALUE_OPTIONS.items():
        e.add_argument(flag, dest=f"opt_{k}", metavar=k.upper(), default=None, help=f"as cfmest estimate {flag}")
    for k, flag in SWITCH_OPTIONS.items():
        e.add_argument(flag, dest=f"opt_{k}", action="store_true", default=None, help=f"as cfmest estimate {flag}")
    b.set_defaults(func=cmd_batch)


def cmd_batch(args) -> int:
    options = {k[len("opt_"):]: v for k, v in vars(args).items() if k.startswith("opt_") and v is not None}
    src = Path(args.source)
    if src.is_dir():
        trials = discover(src, args.models, args.motions, args.measured_name, options)
    else:
        trials = read_manifest(src, options)
    from ..osim.storage import check_output_folder

    check_output_folder(args.output)
    quiet = getattr(args, "quiet", False)
    res = run_batch(trials, args.output, jobs=args.jobs, scheduler=args.scheduler, local_cluster=args.local_cluster,
                    parquet=args.parquet, retry_failed=args.retry_failed, progress=not quiet)
    c = res.counts()
    failed = res.failed()
    if not quiet:
        print(f"{len(res)} trials in {res.seconds:.1f} s: {c['done']} done, {c['failed']} failed, "
              f"{c['skipped']} skipped; wrote {res.path}")
        for r in failed:
            print(f"  failed {r['name']}: {r['error']}")
    return 1 if failed else 0
