"""The tidy ground-reaction table ``<stem>_grf.csv`` as text: one row per frame and foot, in SI units
and normalised to body weight (docs/outputs.md).

The table itself (its columns, rows and normalisation) is built by :mod:`cfmest.method.tables`, the
one builder that :meth:`Estimate.to_pandas <cfmest.method.estimator.Estimate.to_pandas>` uses too;
this module formats it (an empty cell where a value is not defined).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..method.tables import COLUMNS, FEET, Normalisation, flag_codes, support_codes
from ..method.tables import grf_rows as _grf_rows

if TYPE_CHECKING:
    from ..osim.floats import Words

__all__ = ["COLUMNS", "FEET", "Normalisation", "flag_words", "grf_csv", "grf_rows", "support_words"]


def grf_rows(run, norm: Normalisation | None = None) -> np.ndarray:
    """The numeric columns (2N, 11) of a run's table (:func:`cfmest.method.tables.grf_rows`)."""
    return _grf_rows(run.estimate, run.model, norm)


def support_words(state) -> "Words":
    """The support-state column: each frame's :class:`~cfmest.method.support.Support` label."""
    from ..osim.floats import Words

    return Words(*support_codes(state))


def flag_words(run, n: int) -> "Words":
    """The flags column: per frame its plausibility flags separated by ``|`` ("" when none)."""
    from ..osim.floats import Words

    return Words(*flag_codes(run.flags, n))


def grf_csv(run, norm: Normalisation | None = None) -> str:
    """The text of ``<stem>_grf.csv`` (an empty cell where a value is not defined)."""
    from ..osim.floats import Numbers, Words, format_table

    e = run.estimate
    n = len(e)
    header = ",".join(COLUMNS) + "\n"
    if not n:
        return header
    state, flags = support_words(e.state), flag_words(run, n)
    return header + format_table([  # frame-major rows: each frame's left foot, then its right
        Numbers(np.repeat(np.asarray(e.time, float), 2)),
        Words(np.tile(np.arange(len(FEET)), n), FEET),
        Words(np.repeat(state.codes, 2), state.words),
        Numbers(grf_rows(run, norm), blank_nan=True),
        Words(np.repeat(flags.codes, 2), flags.words)], ",")
