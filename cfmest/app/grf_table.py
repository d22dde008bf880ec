"""The tidy ground-reaction table ``<stem>_grf.csv``: one row per frame and foot, in SI units and
normalised to body weight (docs/outputs.md).

Per row: the frame's time and support state, the foot, its force ``f`` (N), centre of pressure
(m, ground frame; empty while the foot carries no load), free moment ``τ = τ_vec · u`` about the
up axis ``u`` (N m), and the same normalised::

    f_BW = f / (m g)            τ_BWh = τ / (m g h)

with ``m`` the model's mass, ``g`` the magnitude of its gravity and ``h`` its height
(:func:`cfmest.model.height.model_height`); the frame's plausibility flags last.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..method.support import Support
from ..model.height import model_height

if TYPE_CHECKING:
    from ..osim.floats import Words

COLUMNS = ("time_s", "foot", "support", "force_x_N", "force_y_N", "force_z_N", "cop_x_m", "cop_y_m", "cop_z_m",
           "free_moment_Nm", "force_x_BW", "force_y_BW", "force_z_BW", "free_moment_BWh", "flags")
FEET = ("left", "right")


@dataclass(frozen=True)
class Normalisation:
    """The body-weight scales: ``mass_kg``, ``gravity_m_s2``, ``height_m`` (NaN when not measurable)."""

    mass_kg: float
    gravity_m_s2: float
    height_m: float

    @property
    def body_weight_N(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @classmethod
    def of(cls, model) -> "Normalisation":
        g = float(np.linalg.norm(np.asarray(model.model.gravity.linear, float)))
        return cls(float(model.total_mass), g, model_height(model))

    def to_dict(self) -> dict:
        return {"mass_kg": self.mass_kg, "gravity_m_s2": self.gravity_m_s2, "body_weight_N": self.body_weight_N,
                "height_m": self.height_m,
                "height_from": "model default pose: top of the highest body (inertia ellipsoid) above the "
                               "lowest sole point"}


def grf_rows(run, norm: Normalisation | None = None) -> np.ndarray:
    """The numeric columns (2N, 11) in row order (frame-major, left then right): force (3), CoP (3),
    free moment, force / BW (3), free moment / (BW h)."""
    e = run.estimate
    norm = norm or Normalisation.of(run.model)
    up = np.asarray(run.model.up, float)
    bw = norm.body_weight_N
    bwh = bw * norm.height_m if np.isfinite(norm.height_m) else np.nan
    blocks = []
    for side in FEET:
        f, p, t = e.foot(side)
        tau = t @ up
        blocks.append(np.column_stack([f, p, tau, f / bw, tau / bwh]))
    return np.stack(blocks, 1).reshape(2 * len(e), -1)  # (N, 2, 11) → frame-major rows


def support_words(state) -> "Words":
    """The support-state column: each frame's :class:`Support` label (its number when not a state)."""
    from ..osim.floats import Words

    labels = {int(s): s.label for s in Support}
    return Words.of(np.asarray(state, np.int64), lambda v: labels.get(v, str(v)))


def flag_words(run, n: int) -> "Words":
    """The flags column: per frame its plausibility flags separated by ``|`` ("" when none)."""
    from ..osim.floats import Words

    if run.flags is None:
        return Words(np.zeros(n, np.int64), ("",))
    return Words(*run.flags.label_codes())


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
