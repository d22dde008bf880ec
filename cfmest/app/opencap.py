"""OpenCap session folders as the input of ``cfmest estimate``.

OpenCap (opencap.ai: videos → markers → OpenSim) hands out one folder per session,
of which cfmest reads two sub-folders::

    <session>/
      OpenSimData/
        Model/        one scaled model, e.g. LaiUhlrich2022_scaled.osim (Rajagopal family)
        Kinematics/   the inverse-kinematics motions, one per trial: <trial>.mot
      (Videos/, MarkerData/, ... : not read)

``cfmest estimate SESSION -o OUT [--trial NAME]`` estimates every trial (or the one named)
with the session's model and writes each trial's files in ``OUT/<trial>/``, the files that
``cfmest estimate MODEL OUT/<trial>.mot`` writes. The folder given may be the session or
its ``OpenSimData`` folder.

The model must be the only ``.osim`` file of ``Model/`` (anything else is refused in one
line that lists what was found); the trials are the ``.mot`` files of ``Kinematics/``, in
name order, named by their stem.

OpenCap's models carry the augmented ("study") markers on the feet: ``r_calc_study`` (heel),
``r_5meta_study`` (fifth metatarsal head) and ``r_toe_study`` (toe), ``L_...`` on the left,
which :func:`cfmest.model.feet.marker_roles` recognises. A model without such markers gets
its feet from the body geometry (:func:`feet_source`), with a warning.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

MODEL_FOLDER = Path("OpenSimData") / "Model"
KINEMATICS_FOLDER = Path("OpenSimData") / "Kinematics"


@dataclass(frozen=True)
class Trial:
    """One trial of a session: its name (the motion's stem) and its IK motion file."""

    name: str
    motion: Path


@dataclass(frozen=True)
class Session:
    """An OpenCap session folder: its model and its trials (name order)."""

    folder: Path
    model: Path
    trials: tuple[Trial, ...]

    def trial(self, name: str) -> Trial:
        """The trial called ``name`` (its motion's stem or file name).

        Raises:
            InputError: When there is none (the message lists the trials).
        """
        for t in self.trials:
            if name in (t.name, t.motion.name):
                return t
        raise InputError(f"--trial {name}: no such trial (trials: {', '.join(t.name for t in self.trials)})",
                         self.folder / KINEMATICS_FOLDER)


def _root(folder: Path) -> Path:
    """The session folder of ``folder`` (the folder itself, or its parent when given ``OpenSimData``)."""
    if not (folder / "OpenSimData").is_dir() and folder.name == "OpenSimData" and (folder / "Model").is_dir():
        return folder.parent
    return folder


def _listing(folder: Path) -> str:
    names = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
    return ", ".join(names) if names else "nothing"


def is_session(folder) -> bool:
    """Whether ``folder`` has the layout of an OpenCap session (or is its ``OpenSimData`` folder)."""
    root = _root(Path(folder))
    return (root / MODEL_FOLDER).is_dir() and (root / KINEMATICS_FOLDER).is_dir()


def read_session(folder) -> Session:
    """The model and trials of an OpenCap session folder (module docstring).

    Raises:
        InputError: One line naming the folder: no ``OpenSimData/Model`` or ``OpenSimData/Kinematics``
            folder, not exactly one ``.osim`` model (the files found are listed), or no ``.mot`` motion.
    """
    given = Path(folder)
    root = _root(given)
    model_dir, kin_dir = root / MODEL_FOLDER, root / KINEMATICS_FOLDER
    if not model_dir.is_dir() or not kin_dir.is_dir():
        raise InputError(f"not an OpenCap session folder: expected {MODEL_FOLDER}/ and {KINEMATICS_FOLDER}/ "
                         f"(found: {_listing(given)})", given)
    models = sorted(p for p in model_dir.iterdir() if p.is_file() and p.suffix.lower() == ".osim")
    if len(models) != 1:
        what = ("no .osim model" if not models else f"{len(models)} .osim models, cfmest needs one")
        raise InputError(f"{what} (found: {_listing(model_dir)})", model_dir)
    motions = sorted(p for p in kin_dir.iterdir() if p.is_file() and p.suffix.lower() == ".mot")
    if not motions:
        raise InputError(f"no .mot motion (found: {_listing(kin_dir)})", kin_dir)
    return Session(root, models[0], tuple(Trial(p.stem, p) for p in motions))


def feet_source(model) -> str:
    """Where the feet of ``model`` came from: ``""`` when from the foot markers, else one line naming the
    foot bodies whose geometry came from the body (recorded at conversion, ``Model.feet_from_bodies``)."""
    bare = model.feet_from_bodies
    if not bare:
        return ""
    return (f"no heel and metatarsal markers on {', '.join(sorted(bare))}: feet from the body geometry "
            "(heel at the foot body's origin, toe at its toes joint)")
