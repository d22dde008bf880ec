"""Locating the public OpenSim example trials.

One function, :func:`data_path`, finds a data file, in this order:

1. the folder named by the environment variable ``CFMEST_DATA_DIR``;
2. ``../shared/data`` beside the checkout (looked for above the current
   directory and above this package's own folder);
3. a download from ``opensim-org/opensim-models`` at a pinned commit, checked
   by SHA-256 with :mod:`pooch` and cached in the user's cache folder.

Files that were produced for this project (not in the public repository) can
only come from 1 or 2; asking for them elsewhere raises
:class:`~cfmest.errors.DataNotFoundError` with a message that says so.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

from .errors import DataNotFoundError

#: Commit of opensim-org/opensim-models that the registry's checksums refer to.
OPENSIM_MODELS_COMMIT = "20a888b9655e73fb84963d6e03eee3752cf6074b"
BASE_URL = f"https://raw.githubusercontent.com/opensim-org/opensim-models/{OPENSIM_MODELS_COMMIT}/"
ENV_VAR = "CFMEST_DATA_DIR"


@dataclass(frozen=True)
class RegistryEntry:
    """One known data file."""

    relpath: str  #: path below the data folder, e.g. ``opensim-gait2354-subject01/x.mot``
    sha256: str
    origin: str | None  #: path in opensim-models, or None when not downloadable from it (made for cfmest, or from elsewhere)


@lru_cache(maxsize=1)
def registry() -> dict[str, RegistryEntry]:
    """The known data files, keyed by relative path."""
    text = resources.files("cfmest").joinpath("registry.txt").read_text()
    out = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        rel, sha, origin = line.split()
        out[rel] = RegistryEntry(rel, sha, None if origin == "-" else origin)
    return out


def _local_roots() -> list[Path]:
    roots = []
    env = os.environ.get(ENV_VAR)
    if env:
        roots.append(Path(env).expanduser())
    for start in (Path.cwd(), Path(__file__).resolve().parent):
        for d in (start, *start.parents):
            cand = d.parent / "shared" / "data" if d.name else None
            if cand is not None and cand.is_dir():
                roots.append(cand)
                break
    return roots


def local_data_dir() -> Path | None:
    """The first local data folder found (env var, then ``../shared/data``), or None."""
    roots = _local_roots()
    return roots[0] if roots else None


def _where(relpath: str) -> str:
    """Where a file was looked for, and how to point cfmest at a copy."""
    looked = [str(r) for r in _local_roots()]
    env = os.environ.get(ENV_VAR)
    places = (f"looked in {', '.join(looked)}" if looked else
              f"no local data folder ({ENV_VAR} {'is ' + repr(env) if env else 'is not set'}, no ../shared/data "
              "beside the checkout)")
    return (f"{places}; set {ENV_VAR} to a folder holding {relpath} (e.g. a copy of the opensim-models "
            "example files laid out as docs/data.md describes)")


def data_path(relpath: str, download: bool = True) -> Path:
    """Path of a data file, found locally or downloaded.

    Args:
        relpath: Path below the data folder, e.g.
            ``"opensim-gait2354-subject01/subject01_walk1_grf.mot"``.
        download: Whether to fall back on a download from the public source.

    Returns:
        A path to an existing file.

    Raises:
        DataNotFoundError: When the file is nowhere to be had.
    """
    for root in _local_roots():
        p = root / relpath
        if p.is_file():
            return p
    entry = registry().get(relpath)
    if entry is None:
        known = ", ".join(sorted(registry()))
        raise DataNotFoundError(f"{relpath}: not a known data file (known: {known})")
    if entry.origin is None:
        raise DataNotFoundError(
            f"{relpath}: not downloadable from opensim-org/opensim-models (made for cfmest or from another source, "
            f"see SOURCES.md); {_where(relpath)}"
        )
    if not download:
        raise DataNotFoundError(f"{relpath}: not found locally and download disabled; {_where(relpath)}")
    try:
        import pooch

        fetched = pooch.retrieve(
            url=BASE_URL + entry.origin,
            known_hash=f"sha256:{entry.sha256}",
            fname=relpath.replace("/", "__"),
            path=pooch.os_cache("cfmest"),
            progressbar=False,
        )
    except Exception as exc:  # network errors, checksum mismatch
        reason = " ".join(str(exc).split())[:200]
        raise DataNotFoundError(f"{relpath}: not found locally and the download from {BASE_URL} failed ({reason}); "
                                f"{_where(relpath)}") from None
    return Path(fetched)


#: Folder of the OpenSim model zoo below the data folder.
ZOO = "opensim-models-zoo"


def zoo_models() -> tuple[str, ...]:
    """Relative paths (for :func:`data_path`) of the OpenSim models of the zoo: the models users bring
    (gait2354/2392, gait10dof18musc, Rajagopal, Hamner, single-leg, contact, no-feet and OpenSim 3.x models)."""
    return tuple(sorted(r for r in registry() if r.startswith(ZOO + "/")))


def trial_path(trial: str, name: str, download: bool = True) -> Path:
    """Shorthand for ``data_path(f"{trial}/{name}")``."""
    return data_path(f"{trial}/{name}", download=download)
