"""The options of ``cfmest estimate`` (shared with ``cfmest batch``, whose manifest rows take them): their
argparse definitions and what they mean, the filter (:func:`filter_spec`), the estimator's
configuration (:func:`estimator_config`) and the energy weights (:func:`parse_weights`,
:func:`resolve_weights`).

argparse only at import: the numerical stack is imported inside the functions that need it, so
``cfmest --help`` stays fast. Every value is checked where it is parsed (:func:`whole`,
:func:`number`, :func:`finite`): a bad one is argparse's one-line error.
"""
from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path

#: the highest Butterworth order of one filter pass (``--filter-order``)
MAX_FILTER_ORDER = 8


def whole(lo: int, hi: int):
    """argparse type: a whole number in ``[lo, hi]``."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"{n} is outside {lo} to {hi}")
        return n
    return parse


def number(lo: float, positive: bool = False):
    """argparse type: a finite number ``>= lo`` (``> lo`` when ``positive``)."""
    def parse(text: str) -> float:
        x = finite(text)
        if x < lo or (positive and x == lo):
            raise argparse.ArgumentTypeError(f"{text!r} must be {'>' if positive else '>='} {lo:g}")
        return x
    return parse


def finite(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return x


def filter_spec(args, motion=None):
    from ..motion.kinematics import FilterSpec

    if args.cutoff is None:  # not given: 6 Hz unless the motion is already smooth (cfmest.motion.smoothness)
        from ..motion.smoothness import assess

        verdict = assess(motion, args.motion) if motion is not None else None
        if verdict is not None and verdict.smooth:
            warnings.warn(f"{args.motion}: {verdict.reason}; not low-passed again (--cutoff HZ to filter)")
            return FilterSpec(None, order=args.filter_order, method=args.filter)
        return FilterSpec(6.0, order=args.filter_order, method=args.filter)
    cutoff = None if args.cutoff == 0 else args.cutoff
    return FilterSpec(cutoff, order=args.filter_order, method=args.filter)


def add_filter_args(p):
    p.add_argument("--cutoff", type=number(0.0), default=None, metavar="HZ",
                   help="low-pass cut-off for the coordinates before differentiation (Hz; 0 = none; default 6, "
                        "or none for a motion that is already smooth, e.g. RRA/CMC output, with a warning)")
    p.add_argument("--filter", choices=("opensim", "butter"), default="opensim",
                   help="'opensim': OpenSim's scheme (reflective padding, Butterworth IIR forward-backward; default); "
                        "'butter': scipy sosfiltfilt")
    p.add_argument("--filter-order", type=whole(1, MAX_FILTER_ORDER), default=3,
                   help=f"Butterworth order of one pass, 1 to {MAX_FILTER_ORDER} (default 3, OpenSim's)")


def add_model_args(p, motion: bool = True):
    p.add_argument("--feet", metavar="LEFT,RIGHT",
                   help="the model's left and right foot bodies (e.g. calcn_l,calcn_r; default: found by name)")
    if motion:
        p.add_argument("--allow-missing-coordinates", action="store_true",
                       help="hold coordinates of the model that the motion lacks at their defaults (default: an error)")


def estimator_config(args):
    from ..method.estimator import EstimatorConfig
    from ..method.support import SupportConfig

    weights = None
    if getattr(args, "weights", None):
        weights = parse_weights(args.weights)
    return EstimatorConfig(weights=weights, grid_points=args.grid,
                           support=SupportConfig(flight_force=args.flight_force),
                           mode=getattr(args, "mode", "paper"))


def parse_weights(text: str) -> dict:
    """``name=w,name=w``, ``q0,q1,q2`` (the paper's factors), a JSON object ``{"name": w, ...}``, or a
    JSON file from ``cfmest calibrate``; every weight finite and > 0."""
    import json

    from ..errors import InputError
    from ..method.weights import check_weights

    p = Path(text)
    if p.suffix == ".json":
        if not p.is_file():
            raise InputError("--weights: no such file", p)
        try:
            d = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"not valid JSON ({exc})", p) from None
        if not isinstance(d, dict) or "weights" not in d:
            raise InputError("no 'weights' entry (expected a file written by cfmest calibrate)", p)
        try:
            return check_weights(d["weights"], "'weights' entry")
        except InputError as exc:
            raise InputError(exc.message, p) from None
    if text.lstrip().startswith("{"):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"--weights: {text!r} is not a valid JSON object ({exc})") from None
        return check_weights(d, "--weights")
    if "=" in text:
        out = {}
        for item in text.split(","):
            name, _, val = item.partition("=")
            try:
                out[name.strip()] = float(val)
            except ValueError:
                raise InputError(f"--weights: {item!r} is not name=number") from None
        return check_weights(out, "--weights")
    try:
        q0, q1, q2 = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--weights: {text!r} is neither 'q0,q1,q2', 'name=w,...', a JSON object "
                         "nor a calibration .json") from None
    for name, x in (("q0", q0), ("q1", q1), ("q2", q2)):
        if not math.isfinite(x) or x <= 0:
            raise InputError(f"--weights: factor {name} = {x:g}; factors must be finite and > 0")
    return {"__factors__": (q0, q1, q2)}


def resolve_weights(model, config):
    from dataclasses import replace

    from ..method.weights import factors_to_weights

    if config.weights and "__factors__" in config.weights:
        q0, q1, q2 = config.weights["__factors__"]
        return replace(config, weights=factors_to_weights(model.coordinates, q0, q1, q2))
    return config


def add_estimate_arguments(e: argparse.ArgumentParser) -> None:
    """The arguments of ``cfmest estimate`` (its parser's description and command are the CLI's)."""
    e.add_argument("model", help=".osim (converted on the fly), a URDF made by cfmest convert, an AddBiomechanics .b3d, "
                                  "or an OpenCap session folder (OpenSimData/Model/*.osim, OpenSimData/Kinematics/*.mot; "
                                  "each trial's files in OUTDIR/<trial>/)")
    e.add_argument("motion", nargs="?", help="coordinates .mot/.sto (OpenSim IK or RRA output); none for a .b3d")
    e.add_argument("--trial", metavar="NAME", help="AddBiomechanics .b3d model or OpenCap session folder: the trial to "
                                                   "estimate (default: all; .b3d needs the b3d extra)")
    e.add_argument("-o", "--output", required=True, help="output folder")
    e.add_argument("--measured", metavar="LOADS", help="measured loads to compare with: an ExternalLoads XML (several "
                   "forces on one foot are summed) or a plain GRF .mot (each plate's stances go to the foot under "
                   "its centre of pressure; the assignment is printed)")
    e.add_argument("--weights", help="energy weights, each finite and > 0: 'q0,q1,q2' (hip adduction, knee, ankle; "
                                     "hip flexion 1), 'coordinate=w,...', a JSON object, or a .json from cfmest "
                                     "calibrate (default: the paper's 1,2.1,0.1)")
    e.add_argument("--grid", type=whole(3, 100_000), default=200,
                   help="grid points on the left sole for a, 3 to 100000 (default 200)")
    e.add_argument("--flight-force", type=number(0.0), default=20.0,
                   help="flight below this vertical force (N, >= 0, default 20)")
    e.add_argument("--ground-height", type=finite, default=None, metavar="M",
                   help="height of the ground plane along the model's up axis (m; default: the model's, 0, unless "
                        "the feet never come within 0.1 m of it: then the lowest point the soles reach, with a warning)")
    e.add_argument("--mode", choices=("contact", "paper"), default="contact",
                   help="'contact' (default): each foot's contact region from its kinematics and continuous load "
                        "transfer through double support (docs/method.md §8-9); 'paper': Li et al. 2023 as published")
    e.add_argument("--no-plots", action="store_true", help="do not write the figures")
    e.add_argument("--exo", metavar="SPEC", help="exoskeleton spec (.toml) merged into the model (its masses in the dynamics)")
    add_filter_args(e)
    add_model_args(e)


def estimate_parser() -> argparse.ArgumentParser:
    """A parser of ``cfmest estimate``'s arguments alone (the command's own validation and defaults)."""
    e = argparse.ArgumentParser(prog="cfmest estimate", allow_abbrev=False)
    add_estimate_arguments(e)
    return e
