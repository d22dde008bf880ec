"""The model cache (cfmest.model.cache): a second load of the same .osim skips the conversion and gives the
same model; changed bytes, options, cfmest version or sidecar format miss; a corrupt entry is rebuilt; no
entry is ever written into the input's folder."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

CORPUS = Path(__file__).parent / "corpus"


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("CFMEST_CACHE_DIR", str(folder))
    return folder / "models"


@pytest.fixture()
def osim(tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    p = inputs / "biped.osim"
    shutil.copyfile(CORPUS / "tiny_biped.osim", p)
    return p


def same_model(a, b):
    """The two models agree: coordinates, mass, feet, and the bodies' placements at a random configuration."""
    assert a.coordinates == b.coordinates and a.nq == b.nq
    assert a.total_mass == b.total_mass
    assert {s: f.geometry.body for s, f in a.feet.items()} == {s: f.geometry.body for s, f in b.feet.items()}
    q = np.random.default_rng(0).uniform(-0.3, 0.3, a.nq)
    pa, pb = a.body_placements(q), b.body_placements(q)
    assert pa.keys() == pb.keys()
    for k in pa:
        np.testing.assert_allclose(pa[k].homogeneous, pb[k].homogeneous, atol=1e-12)


def entries(cache):
    return sorted(cache.glob("*.json")) if cache.exists() else []


def test_second_load_hits_and_gives_the_same_model(cache, osim):
    from cfmest.model.model import Model

    first = Model.load(osim)
    assert not first.from_cache and len(entries(cache)) == 1
    second = Model.load(osim)
    assert second.from_cache
    same_model(first, second)
    assert sorted(p.name for p in osim.parent.iterdir()) == ["biped.osim"]  # nothing beside the input


def test_a_copy_under_another_name_hits_with_its_own_name(cache, osim):
    from cfmest.model.model import Model

    Model.load(osim)
    other = osim.with_name("renamed.osim")
    shutil.copyfile(osim, other)
    m = Model.load(other)
    assert m.from_cache and m.source == str(other)


def test_changed_bytes_miss(cache, osim):
    from cfmest.model.model import Model

    Model.load(osim)
    osim.write_text(osim.read_text() + "\n<!-- edited -->\n")
    m = Model.load(osim)
    assert not m.from_cache and len(entries(cache)) == 2


def test_options_version_and_sidecar_format_are_in_the_key(cache, osim, monkeypatch):
    import cfmest
    from cfmest.model import cache as model_cache
    from cfmest.model import convert
    from cfmest.model.model import Model

    base = model_cache.cache_key(osim, {"feet": None})
    assert base == model_cache.cache_key(osim, {"feet": None})
    assert base != model_cache.cache_key(osim, {"feet": ["calcn_l", "calcn_r"]})
    m = Model.load(osim)
    feet = ",".join(m.feet[s].geometry.body for s in ("left", "right"))
    named = Model.load(osim, feet=feet)  # the same feet, named: another entry
    assert not named.from_cache and len(entries(cache)) == 2
    monkeypatch.setattr(cfmest, "__version__", cfmest.__version__ + ".post1")
    assert model_cache.cache_key(osim, {"feet": None}) != base
    assert not Model.load(osim).from_cache
    monkeypatch.undo()
    monkeypatch.setenv("CFMEST_CACHE_DIR", str(cache.parent))
    monkeypatch.setattr(convert, "SIDECAR_FORMAT", "cfmest-model/99")
    assert model_cache.cache_key(osim, {"feet": None}) != base


@pytest.mark.parametrize("damage", ["garbage", "truncated", "tampered urdf", "wrong key"])
def test_a_corrupt_entry_is_rebuilt_never_used(cache, osim, damage):
    from cfmest.model.model import Model

    good = Model.load(osim)
    (entry,) = entries(cache)
    text = entry.read_text()
    if damage == "garbage":
        entry.write_bytes(b"\x00\xff not json")
    elif damage == "truncated":
        entry.write_text(text[: len(text) // 2])
    else:
        d = json.loads(text)
        if damage == "tampered urdf":  # a mass changed without its digest: must not be served
            d["urdf"] = d["urdf"].replace('<mass value="', '<mass value="1', 1)
        else:
            d["key"] = "0" * 64
        entry.write_text(json.dumps(d))
    again = Model.load(osim)
    assert not again.from_cache
    same_model(good, again)
    third = Model.load(osim)  # the rebuilt entry is good
    assert third.from_cache
    same_model(good, third)


def test_never_written_into_the_input_folder(osim, monkeypatch):
    from cfmest.model.model import Model

    monkeypatch.setenv("CFMEST_CACHE_DIR", str(osim.parent))
    Model.load(osim)
    m = Model.load(osim)
    assert not m.from_cache
    assert sorted(p.name for p in osim.parent.iterdir()) == ["biped.osim"]


def test_cache_off_and_default_folder(tmp_path, osim, monkeypatch):
    from cfmest.model import cache as model_cache
    from cfmest.model.model import Model

    monkeypatch.setenv("CFMEST_CACHE_DIR", "off")
    assert model_cache.cache_dir() is None
    assert not Model.load(osim).from_cache and not Model.load(osim).from_cache
    monkeypatch.delenv("CFMEST_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert model_cache.cache_dir() == tmp_path / "xdg" / "cfmest" / "models"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert model_cache.cache_dir() == tmp_path / "home" / ".cache" / "cfmest" / "models"


def test_an_unwritable_cache_costs_only_the_conversion(tmp_path, osim, monkeypatch):
    from cfmest.model.model import Model

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("CFMEST_CACHE_DIR", str(blocker))
    a, b = Model.load(osim), Model.load(osim)
    assert not a.from_cache and not b.from_cache
    same_model(a, b)
