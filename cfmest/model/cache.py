"""Converted models cached by content, so that a second run on the same ``.osim`` skips the conversion.

An entry holds what :meth:`cfmest.model.model.Model.from_osim` builds the Pinocchio model from: the
URDF text, the sidecar (coordinate map, feet, up axis) and the warnings the conversion gave (given
again on a hit, so that a cached model says what a converted one says). Its key is the SHA-256 of

* the ``.osim`` file's bytes (not its name or time: a copy hits, an edit misses),
* the conversion's options (the feet as named),
* the cfmest version, the sidecar format (:data:`cfmest.model.convert.SIDECAR_FORMAT`) and the
  entry format (:data:`ENTRY_FORMAT`),
* the source of the code the conversion runs (``cfmest/osim`` and ``cfmest/model``), so that a
  changed converter never serves an entry of the old one, even at the same version number.

The entries live in the user's cache folder, :func:`cache_dir`: ``$CFMEST_CACHE_DIR`` when set,
else ``$XDG_CACHE_HOME/cfmest``, else ``~/.cache/cfmest`` (sub-folder ``models``), never in the
input's own folder. ``CFMEST_CACHE_DIR=off`` turns the cache off. An entry is written atomically
(a temporary file renamed into place) and checked on reading (its format, its key and a digest
of its content): an entry that fails any check is removed and rebuilt, never used. Failing to
write the cache (a read-only home, a full disk) costs the next run its conversion, nothing else.
"""
from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Callable

from ..errors import InputError
from ..osim.storage import atomic_write_text

#: version of an entry's layout (part of the key)
ENTRY_FORMAT = "cfmest-model-cache/1"
#: the environment variable that moves (or, ``off``, disables) the cache
ENV = "CFMEST_CACHE_DIR"


def cache_dir() -> Path | None:
    """The folder of the model cache (``None``: cache off)."""
    given = os.environ.get(ENV)
    if given is not None and given.strip().lower() in ("off", "0", "none", ""):
        return None
    if given:
        root = Path(given).expanduser()
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "cfmest"
    return root / "models"


def _code_fingerprint() -> str:
    """SHA-256 of the source of the conversion's layers (``cfmest/osim``, ``cfmest/model``)."""
    global _CODE
    if _CODE is None:
        h = hashlib.sha256()
        pkg = Path(__file__).resolve().parent.parent
        for sub in ("osim", "model"):
            for f in sorted((pkg / sub).glob("*.py")):
                h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
        _CODE = h.hexdigest()
    return _CODE


_CODE: str | None = None


def cache_key(path, options) -> str | None:
    """The key of the conversion of the file ``path`` with ``options`` (JSON-able: strings, numbers,
    lists, None); ``None`` when the options cannot be keyed (then nothing is cached)."""
    from .. import __version__
    from .convert import SIDECAR_FORMAT

    try:
        opts = json.dumps(options, sort_keys=True)
    except (TypeError, ValueError):
        return None
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    record = {"osim_sha256": h.hexdigest(), "options": opts, "cfmest": __version__, "sidecar": SIDECAR_FORMAT,
              "entry": ENTRY_FORMAT, "code": _code_fingerprint()}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def _digest(urdf: str, sidecar: dict, notes: list) -> str:
    return hashlib.sha256(json.dumps([urdf, sidecar, notes], sort_keys=True).encode()).hexdigest()


def read_entry(folder: Path, key: str) -> tuple[str, dict, list] | None:
    """The entry ``key`` as ``(urdf, sidecar, warnings)``; ``None`` when there is none or it fails a check
    (then it is removed)."""
    path = folder / f"{key}.json"
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeError):
        return None
    try:
        d = json.loads(text)
        urdf, sidecar, notes = d["urdf"], d["sidecar"], d["warnings"]
        ok = (d.get("entry") == ENTRY_FORMAT and d.get("key") == key and isinstance(urdf, str)
              and isinstance(sidecar, dict) and isinstance(notes, list) and d.get("digest") == _digest(urdf, sidecar, notes))
    except (ValueError, KeyError, TypeError):
        ok = False
    if not ok:
        try:
            path.unlink()
        except OSError:
            pass
        return None
    return urdf, sidecar, notes


def write_entry(folder: Path, key: str, urdf: str, sidecar: dict, notes: list) -> bool:
    """Store an entry atomically; whether it was stored (a cache that cannot be written is skipped)."""
    text = json.dumps({"entry": ENTRY_FORMAT, "key": key, "urdf": urdf, "sidecar": sidecar, "warnings": notes,
                       "digest": _digest(urdf, sidecar, notes)})
    try:
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(folder / f"{key}.json", text)
        return True
    except (OSError, InputError):  # atomic_write_text reports an OSError as an InputError
        return False


def _category(name: str) -> type[Warning]:
    import builtins

    c = getattr(builtins, name, None)
    return c if isinstance(c, type) and issubclass(c, Warning) else UserWarning


def cached_conversion(path, options, build: Callable[[], tuple[str, dict]]) -> tuple[str, dict, bool]:
    """``(urdf, sidecar, hit)`` of converting ``path`` with ``options``: from the cache when it holds
    them, else ``build()`` (the conversion) and stored. The warnings ``build`` gives are stored with the
    entry and given again on a hit. The sidecar's ``source.path`` is the file's name of this call."""
    folder = cache_dir()
    path = Path(path)
    if folder is not None:
        try:  # never in the input's folder (CFMEST_CACHE_DIR pointing at it)
            here = path.resolve().parent
            if here in (folder.resolve(), folder.resolve().parent):
                folder = None
        except OSError:
            folder = None
    key = cache_key(path, options) if folder is not None else None
    if key is not None and folder is not None:
        entry = read_entry(folder, key)
        if entry is not None:
            urdf, sidecar, notes = entry
            for message, category in notes:
                warnings.warn(message, _category(category), stacklevel=3)
            if isinstance(sidecar.get("source"), dict):
                sidecar["source"]["path"] = path.name
            return urdf, sidecar, True
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        urdf, sidecar = build()
    notes = [[str(w.message), w.category.__name__] for w in caught]
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=3)
    if key is not None and folder is not None:
        write_entry(folder, key, urdf, sidecar, notes)
    return urdf, sidecar, False
