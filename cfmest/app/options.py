"""The command-line options of ``cfmest estimate`` (also taken by ``split``, ``compare`` and every
``cfmest batch`` trial): their argparse definitions, with the defaults of
:data:`cfmest.app.job.DEFAULTS` (one default per option), and the argparse number types.

:func:`estimate_parser` is the estimate command's own parser, so that a batch trial's options are read
exactly as ``cfmest estimate`` reads them without the batch importing the CLI.
"""
from __future__ import annotations

import argparse

from .job import CONTINUITY, DEFAULTS, MODES


#: highest --filter-order (cfmest.motion.kinematics.MAX_ORDER, not imported here to keep --help fast)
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
    if x != x or x in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return x


def add_filter_args(p):
    p.add_argument("--cutoff", type=number(0.0), default=DEFAULTS.cutoff, metavar="HZ",
                   help="low-pass cut-off for the coordinates before differentiation (Hz; 0 = none; default 6, "
                        "or none for a motion that is already smooth, e.g. RRA/CMC output, with a warning)")
    p.add_argument("--filter", choices=("opensim", "butter"), default=DEFAULTS.filter,
                   help="'opensim': OpenSim's scheme (reflective padding, Butterworth IIR forward-backward; default); "
                        "'butter': scipy sosfiltfilt")
    p.add_argument("--filter-order", type=whole(1, MAX_FILTER_ORDER), default=DEFAULTS.filter_order,
                   help=f"Butterworth order of one pass, 1 to {MAX_FILTER_ORDER} (default 3, OpenSim's)")


def add_model_args(p, motion: bool = True):
    p.add_argument("--feet", metavar="LEFT,RIGHT",
                   help="the model's left and right foot bodies (e.g. calcn_l,calcn_r; default: found by name)")
    if motion:
        p.add_argument("--allow-missing-coordinates", action="store_true",
                       help="hold coordinates of the model that the motion lacks at their defaults (default: an error)")


def add_estimator_args(p):
    """The estimator options of ``cfmest estimate`` (also ``split`` and ``compare``), defaults :data:`cfmest.app.job.DEFAULTS`."""
    p.add_argument("--mode", choices=MODES, default=DEFAULTS.mode,
                   help=f"'contact' (default {DEFAULTS.mode!r}): each foot's contact region from its kinematics and "
                        "continuous load transfer through double support (docs/method.md §8-9); 'paper': Li et al. "
                        "2023 as published")
    p.add_argument("--continuity", choices=CONTINUITY, default=DEFAULTS.continuity,
                   help=f"mode 'contact': the feet's shares through double support, 'phase' (default "
                        f"{DEFAULTS.continuity!r}: whole double-support phases), 'causal' (frame by frame, no "
                        "look-ahead, as a controller's step) or 'none' (docs/method.md §9)")
    p.add_argument("--weights", default=DEFAULTS.weights,
                   help="energy weights, each finite and > 0: 'q0,q1,q2' (hip adduction, knee, ankle; "
                        "hip flexion 1), 'coordinate=w,...', a JSON object, or a .json from cfmest "
                        "calibrate (default: the paper's 1,2.1,0.1)")
    p.add_argument("--grid", type=whole(3, 100_000), default=DEFAULTS.grid,
                   help=f"grid points on the left sole for a, 3 to 100000 (default {DEFAULTS.grid})")
    p.add_argument("--flight-force", type=number(0.0), default=DEFAULTS.flight_force,
                   help=f"flight below this vertical force (N, >= 0, default {DEFAULTS.flight_force:g})")


def add_estimate_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``cfmest estimate`` (inputs, outputs and every estimate option)."""
    p.add_argument("model", help=".osim (converted on the fly), a URDF made by cfmest convert, an AddBiomechanics .b3d, "
                                  "or an OpenCap session folder (OpenSimData/Model/*.osim, OpenSimData/Kinematics/*.mot); "
                                  "a .b3d or a session: each trial's files in OUTDIR/<trial>/")
    p.add_argument("motion", nargs="?", help="coordinates .mot/.sto (OpenSim IK or RRA output); none for a .b3d")
    p.add_argument("--trial", metavar="NAME", help="AddBiomechanics .b3d model or OpenCap session folder: the trial to "
                                                   "estimate (default: all; .b3d needs the b3d extra)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--measured", metavar="LOADS", help="measured loads to compare with: an ExternalLoads XML (several "
                   "forces on one foot are summed) or a plain GRF .mot (each plate's stances go to the foot under "
                   "its centre of pressure; the assignment is printed)")
    add_estimator_args(p)
    p.add_argument("--ground-height", type=finite, default=DEFAULTS.ground_height, metavar="M",
                   help="height of the ground plane along the model's up axis (m; default: the model's, 0, unless "
                        "the feet never come within 0.1 m of it: then the lowest point the soles reach, with a warning)")
    p.add_argument("--no-plots", action="store_true", help="do not write the figures")
    p.add_argument("--exo", metavar="SPEC", help="exoskeleton spec (.toml) merged into the model (its masses in the "
                                                 "dynamics, its device moments in _id.sto)")
    p.add_argument("--b3d-accelerations", action="store_true",
                   help="a .b3d file: use its own velocities and accelerations (default: its coordinates filtered and "
                        "differentiated like any motion)")
    add_filter_args(p)
    add_model_args(p)


def estimate_parser() -> argparse.ArgumentParser:
    """A parser of ``cfmest estimate``'s arguments alone (no subcommand word), abbreviations refused."""
    p = argparse.ArgumentParser(prog="cfmest estimate", allow_abbrev=False)
    add_estimate_arguments(p)
    return p
