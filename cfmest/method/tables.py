"""An estimate as tables: the one builder of each table cfmest writes or hands to pandas.

* The tidy ground-reaction table (``<stem>_grf.csv``, :meth:`Estimate.to_pandas
  <cfmest.method.estimator.Estimate.to_pandas>`): one row per frame and foot, frame-major (each
  frame's left foot, then its right), with the foot's force ``f`` (N), centre of pressure (m,
  ground frame; NaN while the foot carries no load), free moment ``τ = τ_vec · u`` about the up
  axis ``u`` (N m), and the same normalised::

      f_BW = f / (m g)            τ_BWh = τ / (m g h)

  with ``m`` the model's mass, ``g`` the magnitude of its gravity and ``h`` its height
  (:func:`cfmest.model.height.model_height`); the frame's support state and plausibility flags.
* The OpenSim ground reaction motion (``<stem>_cfm.mot``, :func:`grf_motion`).
* The generalised forces on the model's coordinates with OpenSim's inverse-dynamics names
  (``<stem>_id.sto``, :func:`generalized_force_table`) and normalised (:func:`normalise_forces`):
  per kilogram of body mass, ``M / m`` (N m/kg; N/kg for a translational coordinate), or in per
  cent of body weight × height, ``100 M / (m g h)`` (% BW·h, OpenCap's ``BWht``; % BW for a
  translational coordinate, ``100 F / (m g)``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..model.height import model_height
from ..osim.storage import Table
from .support import Support

#: the columns of the tidy table (``_grf.csv``), in order
COLUMNS = ("time_s", "foot", "support", "force_x_N", "force_y_N", "force_z_N", "cop_x_m", "cop_y_m", "cop_z_m",
           "free_moment_Nm", "force_x_BW", "force_y_BW", "force_z_BW", "free_moment_BWh", "flags")
#: the numeric columns of the tidy table (:func:`grf_rows`)
NUMBERS = COLUMNS[3:-1]
FEET = ("left", "right")
#: OpenSim's one-letter side of the ground-reaction column names
SHORT = {"left": "l", "right": "r"}
#: the normalisations of the generalised forces: name → (moment unit, force unit)
NORMALISATIONS = {"per_kg": ("N*m/kg", "N/kg"), "bwh": ("%BW*h", "%BW")}


@dataclass(frozen=True)
class Normalisation:
    """The body-weight scales: ``mass_kg``, ``gravity_m_s2``, ``height_m`` (NaN when not measurable).

    ``height_from`` says where the height comes from: measured on the model
    (:func:`cfmest.model.height.model_height`) or given by the caller."""

    mass_kg: float
    gravity_m_s2: float
    height_m: float
    height_from: str = ("model default pose: top of the highest body (inertia ellipsoid) above the "
                        "lowest sole point")

    @property
    def body_weight_N(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @classmethod
    def of(cls, model, height_m: float | None = None) -> "Normalisation":
        """The model's scales; ``height_m`` replaces the measured height (e.g. the subject's)."""
        g = float(np.linalg.norm(np.asarray(model.model.gravity.linear, float)))
        if height_m is None:
            return cls(float(model.total_mass), g, model_height(model))
        h = float(height_m)
        if not (np.isfinite(h) and h > 0):
            raise InputError(f"height_m must be a positive number of metres, got {height_m!r}")
        return cls(float(model.total_mass), g, h, "given")

    def to_dict(self) -> dict:
        return {"mass_kg": self.mass_kg, "gravity_m_s2": self.gravity_m_s2, "body_weight_N": self.body_weight_N,
                "height_m": self.height_m, "height_from": self.height_from}


def grf_rows(estimate, model, norm: Normalisation | None = None) -> np.ndarray:
    """The numeric columns (2N, 11) of the tidy table (:data:`NUMBERS`) in row order (frame-major, left
    then right): force (3), CoP (3), free moment, force / BW (3), free moment / (BW h)."""
    norm = norm or Normalisation.of(model)
    up = np.asarray(model.up, float)
    bw = norm.body_weight_N
    bwh = bw * norm.height_m if np.isfinite(norm.height_m) else np.nan
    blocks = []
    for side in FEET:
        f, p, t = estimate.foot(side)
        tau = t @ up
        blocks.append(np.column_stack([f, p, tau, f / bw, tau / bwh]))
    return np.stack(blocks, 1).reshape(2 * len(estimate), -1)  # (N, 2, 11) → frame-major rows


def support_codes(state) -> tuple[np.ndarray, tuple[str, ...]]:
    """The support-state column as ``(codes, words)``: frame ``i``'s label is ``words[codes[i]]``
    (:class:`Support`'s label; its number when the value is not a state)."""
    state = np.asarray(state, np.int64)
    values, codes = np.unique(state, return_inverse=True)
    labels = {int(s): s.label for s in Support}
    return codes.reshape(-1).astype(np.int64), tuple(labels.get(int(v), str(int(v))) for v in values)


def flag_codes(flags, n: int) -> tuple[np.ndarray, tuple[str, ...]]:
    """The flags column as ``(codes, words)``: per frame its plausibility flags separated by ``|``
    ("" when none; every frame "" when ``flags`` is None)."""
    if flags is None:
        return np.zeros(n, np.int64), ("",)
    return flags.label_codes()


def tidy_columns(estimate, model, flags, norm: Normalisation | None = None) -> dict[str, np.ndarray]:
    """The tidy table as ``{column: (2N,) array}`` in :data:`COLUMNS` order: floats, and the text
    columns ``foot``, ``support`` and ``flags`` as arrays of str."""
    n = len(estimate)
    rows = grf_rows(estimate, model, norm) if n else np.zeros((0, len(NUMBERS)))
    s_codes, s_words = support_codes(estimate.state)
    f_codes, f_words = flag_codes(flags, n)
    out: dict[str, np.ndarray] = {"time_s": np.repeat(np.asarray(estimate.time, float), 2),
                                  "foot": np.array(FEET * n, dtype=object),
                                  "support": np.array(s_words, dtype=object)[np.repeat(s_codes, 2)]}
    out.update({name: rows[:, j] for j, name in enumerate(NUMBERS)})
    out["flags"] = np.array(f_words, dtype=object)[np.repeat(f_codes, 2)]
    return out


def hold_last(p: np.ndarray) -> np.ndarray:
    """Fill NaN rows with the last finite row (leading NaNs with the first finite one, else 0)."""
    p = p.copy()
    ok = np.all(np.isfinite(p), axis=1)
    if not ok.any():
        return np.zeros_like(p)
    idx = np.where(ok, np.arange(len(p)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(ok))
    idx[: first] = first
    return p[idx]


def grf_motion(estimate, name: str = "") -> Table:
    """The estimate as an OpenSim motion of ground reaction forces (``ground_force_{r,l}_v*`` ...): the
    ``_cfm.mot`` table. A foot in the air has zero force and torque and its CoP held at its last value
    (before its first contact: its first value)."""
    cols, data = [], []
    for side in ("right", "left"):
        s = SHORT[side]
        f, p, t = estimate.foot(side)
        p = hold_last(p)
        for prefix, arr in ((f"ground_force_{s}_v", f), (f"ground_force_{s}_p", p), (f"ground_torque_{s}_", t)):
            for k, ax in enumerate("xyz"):
                cols.append(f"{prefix}{ax}")
                data.append(arr[:, k])
    values = np.stack(data, 1) if data and len(estimate) else np.zeros((len(estimate), len(cols)))
    return Table(time=estimate.time, columns=tuple(cols), data=values, name=name, in_degrees=False)


def generalized_force_labels(model) -> tuple[str, ...]:
    """OpenSim's inverse-dynamics column names for :attr:`Model.output_coordinates`:
    ``<coordinate>_moment`` for rotational coordinates, ``<coordinate>_force`` for
    translational and coupled ones (as OpenSim's ``InverseDynamicsTool`` labels them)."""
    if model.cmap is None:
        return tuple(f"{n}_moment" for n in model.coordinates)
    return tuple(f"{n}_moment" if mt == "rotational" else f"{n}_force"
                 for n, mt in zip(model.cmap.all_coordinates, model.cmap.all_motion_types))


def generalized_force_table(model, time, forces, name: str = "Inverse Dynamics Generalized Forces") -> Table:
    """A table of generalised forces on :attr:`Model.output_coordinates` (``forces``: (N, n)) with OpenSim's
    column names, in OpenSim's column order (its multibody-tree order) when the model knows it."""
    labels = generalized_force_labels(model)
    forces = np.asarray(forces, float)
    order = list(range(len(labels)))
    if model.multibody_order and sorted(model.multibody_order) == sorted(model.output_coordinates):
        index = {n: i for i, n in enumerate(model.output_coordinates)}
        order = [index[n] for n in model.multibody_order]
    return Table(time=time, columns=tuple(labels[i] for i in order), data=forces[:, order], name=name,
                 in_degrees=False)


def normalise_forces(table: Table, norm: Normalisation, how: str) -> Table:
    """A generalised-force table (OpenSim's names: ``*_moment``, ``*_force``) normalised ``how``:

    * ``"per_kg"``: every column / m (N m/kg for moments, N/kg for forces);
    * ``"bwh"``: moments ``100 M / (m g h)`` (% BW·h), forces ``100 F / (m g)`` (% BW).

    Other columns (e.g. an exoskeleton's ``exo_<joint>_moment``) are moments. The table's header
    gets ``units``, ``mass_kg``, and for ``"bwh"`` ``body_weight_N`` and ``height_m``.

    Raises:
        InputError: An unknown ``how``, or ``"bwh"`` without a height (give ``height_m``).
    """
    if how not in NORMALISATIONS:
        raise InputError(f"normalise must be one of {', '.join(map(repr, NORMALISATIONS))} or None, got {how!r}")
    force = np.array([c.endswith("_force") for c in table.columns], bool)
    header = dict(table.header)
    header["mass_kg"] = repr(norm.mass_kg)
    if how == "per_kg":
        scale = np.full(len(table.columns), 1.0 / norm.mass_kg)
    else:
        if not (np.isfinite(norm.height_m) and norm.height_m > 0):
            raise InputError("the model's height cannot be measured (it needs feet), so moments cannot be given in "
                             "% body weight x height: give the height (height_m=)")
        bw = norm.body_weight_N
        scale = np.where(force, 100.0 / bw, 100.0 / (bw * norm.height_m))
        header.update(body_weight_N=repr(bw), height_m=repr(norm.height_m))
    moment_unit, force_unit = NORMALISATIONS[how]
    header["units"] = f"{moment_unit}(moments),{force_unit}(forces)"
    return replace(table, data=table.data * scale, header=header,
                   name=f"{table.name} ({moment_unit})" if table.name else moment_unit)
