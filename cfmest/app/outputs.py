"""The outputs of ``cfmest estimate`` (and ``split``): OpenSim-ready tables, the per-frame states,
the summary, all formatted first and then written all or nothing.

:func:`write_outputs` writes ``<stem>_cfm.mot`` (OpenSim GRF columns), ``<stem>_cfm.xml``
(ExternalLoads that OpenSim's inverse dynamics reads), ``<stem>_id.sto`` (joint moments),
``<stem>_id_per_kg.sto`` and ``<stem>_id_bwh.sto`` (the joint moments normalised,
:func:`cfmest.method.tables.normalise_forces`), ``<stem>_states.csv``, ``<stem>_grf.csv`` (tidy, SI and body-weight units, :mod:`cfmest.app.grf_table`),
``<stem>_events.csv`` (foot strike / foot off, :mod:`cfmest.app.events`), ``<stem>_summary.json``
and the figures (docs/outputs.md lists them all); :func:`write_all` is the
all-or-nothing writer (a staging folder renamed into place).
"""
from __future__ import annotations

import dataclasses
import json
import time as _time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..method.support import Support
from ..osim.loads import ExternalForce, ExternalLoads, format_external_loads, read_measured_loads
from ..osim.storage import (
    Table,
    atomic_write_text,
    claim_outputs,
    format_storage,
    prepare_output_folder,
    record_outputs,
)
from .events import detect_events, events_csv, events_summary
from ..method.tables import Normalisation, generalized_force_table, grf_motion, normalise_forces
from .grf_table import flag_words, grf_csv, support_words
from .pipeline import SHORT, SIDES, EstimationRun, compare, measured_raw_and_matched, stage


def cfm_table(run: EstimationRun) -> Table:
    """The estimate as an OpenSim motion of ground reaction forces (``ground_force_{r,l}_v*`` ...;
    :func:`cfmest.method.tables.grf_motion`)."""
    return grf_motion(run.estimate, f"{run.stem}_cfm")


def external_loads(run: EstimationRun, datafile: str) -> ExternalLoads:
    """ExternalLoads applying the ``_cfm.mot`` columns to the model's foot bodies (ground frame)."""
    forces = tuple(
        ExternalForce(name=f"cfm_{side}", applied_to_body=run.model.feet[side].geometry.body,
                      force_identifier=f"ground_force_{SHORT[side]}_v", point_identifier=f"ground_force_{SHORT[side]}_p",
                      torque_identifier=f"ground_torque_{SHORT[side]}_")
        for side in ("right", "left"))
    return ExternalLoads(forces=forces, datafile=datafile, name=f"{run.stem}_cfm")


def id_table(run: EstimationRun) -> Table:
    """Joint moments with the estimated loads, OpenSim's column names."""
    e = run.estimate
    table = generalized_force_table(run.model, e.time, e.joint_moments,
                                    "Inverse Dynamics Generalized Forces (cfmest estimated loads)")
    if not run.device_moments:
        return table
    # an exoskeleton's joints: exo_<joint>_moment, the torque about each device axis (cfmest.model.exo)
    extra = [f"exo_{name}_moment" for name in run.device_moments]
    data = np.column_stack([table.data, *(np.asarray(v, float) for v in run.device_moments.values())])
    return dataclasses.replace(table, columns=table.columns + tuple(extra), data=data)


def states_csv(run: EstimationRun) -> str:
    """Per frame: time, support state, ``a``, ``k``, ``E``, the residual moment, projected, flags
    (an empty cell where a value is not defined)."""
    from ..osim.floats import Numbers, Words, format_table

    e = run.estimate
    header = "time,state,a,k,energy,residual_x,residual_y,residual_z,projected,flags\n"
    if not len(e):
        return header
    return header + format_table([
        Numbers(np.asarray(e.time, float)), support_words(e.state),
        Numbers(np.column_stack([e.a, e.k, e.energy, e.residual]), blank_nan=True),
        Words.of(np.asarray(e.projected).astype(np.int64)), flag_words(run, len(e))], ",")


def summary(run: EstimationRun, report=None, report_matched=None, events: dict | None = None,
            normalisation: dict | None = None) -> dict:
    e = run.estimate
    counts = {Support(s).label: int((e.state == s).sum()) for s in Support}
    cfg = asdict(run.config)
    cfg["weights"] = dict(run.weights or run.config.weights or {})
    out = {
        "model": {"name": run.model.name, "source": run.model.source, "mass_kg": run.model.total_mass,
                  "feet": {s: run.model.feet[s].geometry.body for s in SIDES}},
        "motion": run.motion_path,
        "frames": len(e),
        "time_range_s": [float(e.time[0]), float(e.time[-1])] if len(e) else None,
        "filter": asdict(run.spec),
        "estimator": cfg,
        "support_frames": counts,
        "projected_frames": int(e.projected.sum()),
        "flags": run.flags.counts() if run.flags is not None else {},
        # the parts of the method that could not apply and their frames (never a silent change of method)
        "method_fallbacks": [note.to_dict() for note in getattr(e, "method_notes", ())],
        "ground": run.ground,
        "timings": run.timings.to_dict(),
    }
    if run.job:
        out["job"] = run.job  # every option used, the inputs, cfmest version, command and time (cfmest.app.job)
    if normalisation is not None:
        out["normalisation"] = normalisation
    if events is not None:
        out["events"] = events
    if report is not None:
        out["validation_raw"] = report.to_dict()
    if report_matched is not None:
        out["validation_matched"] = report_matched.to_dict()
    return out


def write_all(outdir, writers: dict, figures: dict | None = None, inputs=()) -> list[Path]:
    """Write several files into ``outdir`` all or nothing, never over anything cfmest did not make.

    Each ``writers[name](path)`` writes one file; each ``figures[name]`` is a matplotlib
    figure (saved, then closed). First the output rule is checked for every name
    (:func:`cfmest.osim.storage.claim_outputs`: no file there, or one cfmest wrote and nobody
    changed; never one of ``inputs``, the command's input files). Everything is then written
    into a hidden staging folder inside ``outdir`` and renamed into place, so a failure before
    the renames leaves ``outdir`` as it was (and removes it when this call created it); the
    files written are added to the folder's ledger (:func:`cfmest.osim.storage.record_outputs`).
    The figures are closed in any case.

    Raises:
        InputError: When the rule refuses a name, or ``outdir`` or a file cannot be written.
    """
    import shutil
    import tempfile

    figures = dict(figures or {})
    staging = None
    created = False
    names: list[str] = []
    try:
        claim_outputs(outdir, [*writers, *figures], inputs)
        outdir, created = prepare_output_folder(outdir)
        try:
            staging = Path(tempfile.mkdtemp(prefix=".cfmest-", suffix=".partial", dir=outdir))
        except OSError as exc:
            raise InputError(f"cannot write in the output folder: {exc.strerror or exc}", outdir) from None
        for name, write in writers.items():
            try:
                write(staging / name)
            except OSError as exc:
                raise InputError(f"cannot write file: {exc.strerror or exc}", outdir / name) from None
            except InputError as exc:  # name the destination, not the staging file
                if exc.path is not None and exc.path.startswith(str(staging)):
                    raise InputError(exc.message, outdir / name, exc.line) from None
                raise
            names.append(name)
        if figures:
            from ..app.plots import save_figure

            for name in list(figures):
                try:
                    save_figure(figures.pop(name), staging / name)
                except OSError as exc:
                    raise InputError(f"cannot write file: {exc.strerror or exc}", outdir / name) from None
                names.append(name)
        for name in names:
            try:
                (staging / name).replace(outdir / name)
            except OSError as exc:
                raise InputError(f"cannot write file: {exc.strerror or exc}", outdir / name) from None
        record_outputs(outdir, names)
    except BaseException:
        if figures:
            from ..app.plots import pyplot

            for fig in figures.values():
                pyplot().close(fig)
        if created:
            shutil.rmtree(outdir, ignore_errors=True)
        raise
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    return [Path(outdir) / name for name in names]


def write_outputs(run: EstimationRun, outdir, measured=None, plots: bool = True, mask=None) -> list[Path]:
    """Write every output of ``cfmest estimate`` (see the CLI help); returns the paths written.

    All of it is computed and formatted first (the time it takes is ``timings.writing_s`` in
    the summary), then written all or nothing (:func:`write_all`). ``measured``: a
    :class:`~cfmest.osim.loads.MeasuredLoads` (or its path) to compare with; ``mask``: (N,) the
    frames compared (None: all).
    """
    t0 = _time.perf_counter()
    stem = run.stem
    report = report_m = None
    meas = meas_cop = None
    if measured is not None:
        measured = read_measured_loads(measured)
        raw, matched = measured_raw_and_matched(run.model, measured, run.state.time, run.spec, q=run.state.q)
        report = compare(run, measured, "raw", mask=mask, measured=raw)
        report_m = compare(run, measured, "matched", mask=mask, measured=matched, residual=report.residual)
        meas, meas_cop = raw
    threshold = run.config.support.flight_force
    ev_est = detect_events(run.estimate.time, {s: run.estimate.foot(s)[0] for s in SIDES}, run.model.up,
                           threshold, "estimate")
    ev_meas = None if meas is None else detect_events(run.estimate.time, meas, run.model.up, threshold, "measured")
    norm = Normalisation.of(run.model)
    t_figures = _time.perf_counter()
    figs = {}
    if plots:
        with stage("drawing the figures"):
            figs = _figure_pngs(run, measured, meas, meas_cop, ev_est, ev_meas)
    figures_s = _time.perf_counter() - t_figures
    # each table is formatted in one compiled call on both cores (cfmest.osim.floats): one after
    # the other, as running them side by side would only put four threads on two cores
    texts = {f"{stem}_cfm.mot": _storage_text(cfm_table(run), stem + "_cfm.mot"),
             f"{stem}_cfm.xml": format_external_loads(external_loads(run, f"{stem}_cfm.mot")),
             f"{stem}_states.csv": states_csv(run),
             f"{stem}_grf.csv": grf_csv(run, norm),
             f"{stem}_events.csv": events_csv(ev_est + (ev_meas or []))}
    if run.estimate.joint_moments is not None:
        moments = id_table(run)
        texts[f"{stem}_id.sto"] = _storage_text(moments, stem + "_id.sto")
        # the same normalised (N m/kg; % body weight x height, when the model's height is known)
        for how in ("per_kg", "bwh") if np.isfinite(norm.height_m) else ("per_kg",):
            texts[f"{stem}_id_{how}.sto"] = _storage_text(normalise_forces(moments, norm, how), f"{stem}_id_{how}.sto")
    timings = dataclasses.replace(run.timings, writing_s=_time.perf_counter() - t0 - figures_s,  # the files follow
                                  figures_s=figures_s)
    texts[f"{stem}_summary.json"] = summary_json(summary(dataclasses.replace(run, timings=timings), report,
                                                         report_m, events_summary(ev_est, ev_meas, threshold),
                                                         norm.to_dict()))
    writers = {name: (lambda p, text=text: atomic_write_text(p, text)) for name, text in texts.items()}
    writers.update({name: (lambda p, png=png: _write_png(p, png)) for name, png in figs.items()})
    return write_all(outdir, writers, inputs=run_inputs(run, measured))


def _figure_pngs(run: EstimationRun, measured, meas, meas_cop, ev_est, ev_meas) -> dict[str, bytes]:
    """The figures of ``cfmest estimate`` (:mod:`cfmest.app.plots`), drawn and encoded: ``{name: PNG}``."""
    from .plots import cfm_figure, close_figure, cop_figure, energy_figure, figure_png, stance_figure

    stem = run.stem
    makers = {f"{stem}_cfm.png": lambda: cfm_figure(run, meas),
              f"{stem}_energy.png": lambda: energy_figure(run),
              f"{stem}_stance.png": lambda: stance_figure(run, ev_est, meas, ev_meas),
              f"{stem}_cop.png": lambda: cop_figure(run, meas_cop)}
    if measured is not None and not measured.grf and run.estimate.joint_moments is not None:
        from .inverse_dynamics import coordinate_forces_with_loads, measured_body_loads
        from .plots import moments_figure

        def moments():
            loads = measured_body_loads(run.model, measured, run.state.time)
            return moments_figure(run, coordinate_forces_with_loads(run.model, run.state, loads))

        makers[f"{stem}_moments.png"] = moments
    out = {}
    for name, make in makers.items():
        fig = make()
        try:
            out[name] = figure_png(fig)
        finally:
            close_figure(fig)
    return out


def _write_png(path, png: bytes) -> None:
    """One figure's PNG (:func:`cfmest.app.plots.figure_png`) into the staging folder of :func:`write_all`."""
    Path(path).write_bytes(png)


def run_inputs(run: EstimationRun, measured=None) -> list[str]:
    """The input files of a run (model, motion, measured loads and their data file): outputs never replace them."""
    return [str(p) for p in (run.model.source, run.motion_path) if p] + measured_inputs(measured)


def measured_inputs(measured) -> list[str]:
    """The files of measured loads (a :class:`~cfmest.osim.loads.MeasuredLoads`, a path or None): the
    document and the data file it names."""
    if measured is None:
        return []
    measured = read_measured_loads(measured)
    out = [measured.path]
    doc = measured.document
    if doc is not None and doc.datafile:
        folder = Path(measured.path).parent
        out += [str(folder / doc.datafile), str(folder / doc.datafile.replace("\\", "/"))]
    return out


def _storage_text(table: Table, name: str) -> str:
    """The storage text of ``table`` (non-finite values refused, naming the file)."""
    if not np.isfinite(table.data).all() or not np.isfinite(table.time).all():
        r, c = np.argwhere(~np.isfinite(np.column_stack([table.time, table.data])))[0]
        raise InputError(f"cannot write a non-finite value at row {r}, column {c}", name)
    return format_storage(table)


def summary_json(d: dict) -> str:
    """Strict JSON (RFC 8259: no NaN or Infinity tokens): non-finite numbers become ``null``."""
    return json.dumps(_finite_json(d), indent=1, default=_json_default, allow_nan=False) + "\n"


def _finite_json(o):
    if isinstance(o, dict):
        return {str(k): _finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite_json(o.tolist())
    if isinstance(o, (np.floating, np.integer)):
        o = o.item()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
