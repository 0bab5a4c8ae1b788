"""Merged pores as a pipeline stage: scene key, cache keys (unmerged keys unchanged), the
cached merge stage, and the --merge option of `granpore network`, `curves` and `run`."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from granpore.cache import StageCache
from granpore.network import PoreNetwork
from granpore.network.testing import random_packing
from granpore.packing.io import write_xyzr
from granpore.pipeline import plan, run_scene
from granpore.scene import SceneError, from_dict, load_scene


def granpore(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "granpore.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_unmerged_hashes_are_those_before_the_merge_key():
    """Hashes of the shipped 'tiny' scene as computed by granpore before [network] merge
    existed (commit 10cdf6a): unmerged cache keys must not move."""
    s = load_scene("tiny")
    before = ("f6da4572363a1dbb", "2fd7d0eceb66fb6a", "c6ef978ed1a561ac")
    assert (s.hash(), s.stage_hash("network"), s.stage_hash("invasion")) == before
    none = s.replace(**{"network.merge": "none"})
    assert (none.hash(), none.stage_hash("network"), none.stage_hash("invasion")) == before
    m = s.replace(**{"network.merge": "throat"})
    assert m.stage_hash("network") == before[1]          # the unit network is shared
    assert m.stage_hash("invasion") != before[2]
    assert m.stage_hash("invasion") == s.replace(
        **{"network.merge": "throat:0.85"}).stage_hash("invasion")
    assert m.stage_hash("invasion") != s.replace(
        **{"network.merge": "throat:0.9"}).stage_hash("invasion")


@pytest.mark.parametrize("bad", ["thraot", "throat:abc", "overlap:0", "none:1"])
def test_scene_key_rejects_bad_values(bad):
    raw = {"material": {"psd": {"kind": "monodisperse", "radius": 1e-4}},
           "network": {"merge": bad}}
    with pytest.raises(SceneError) as e:
        from_dict(raw)
    msg = str(e.value)
    assert "network.merge" in msg and repr(bad) in msg and "throat" in msg


@pytest.fixture(scope="module")
def packing_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("pk")
    pk = random_packing(400, porosity=0.38, seed=5)
    return write_xyzr(pk, d / "pk.xyzr")


def scene_for(packing_file, merge=None):
    raw = {"name": "m", "material": {"psd": {"kind": "monodisperse", "radius": 1e-4}},
           "packing": {"file": str(packing_file)},
           "invasion": {"processes": ["primary_drainage", "main_imbibition"]}}
    if merge is not None:
        raw["network"] = {"merge": merge}
    return from_dict(raw)


def test_merge_stage_is_cached(packing_file, tmp_path):
    cache = StageCache(tmp_path / "cache")
    plain = run_scene(scene_for(packing_file), cache=cache, figure=False)
    sc = scene_for(packing_file, "throat")
    assert [r["stage"] for r in plan(sc, cache)] == ["packing", "network", "merge",
                                                      "invasion", "fit"]
    first = run_scene(sc, tmp_path / "out", cache=cache, figure=False)
    assert first.cached["network"] and not first.cached["merge"]
    assert first.network.merged and first.network.n_pores < plain.network.n_pores
    again = run_scene(sc, cache=cache, figure=False)
    assert again.cached["merge"] and again.cached["invasion"]
    np.testing.assert_array_equal(again.network.unit_pore, first.network.unit_pore)
    s_plain = plain.curves["main_imbibition"].s_max
    s_merged = first.curves["main_imbibition"].s_max
    assert s_merged > s_plain
    back = PoreNetwork.load(tmp_path / "out" / "network.npz")
    assert back.metadata["merge"]["label"] == "throat:0.85"
    other = run_scene(scene_for(packing_file, "overlap"), cache=cache, figure=False)
    assert not other.cached["merge"] and other.network.metadata["merge"]["criterion"] == \
        "overlap"


def test_cli_merge_options(packing_file, tmp_path):
    r = granpore("network", str(packing_file), "--out", str(tmp_path / "n"), "--merge",
                 "throat:0.9", "--vtk")
    assert r.returncode == 0, r.stderr
    assert "largest_pore_share" in r.stdout and "throat:0.9" in r.stdout
    net = PoreNetwork.load(tmp_path / "n" / "network.npz")
    assert net.merged and (tmp_path / "n" / "network.vtk").is_file()
    r = granpore("curves", str(packing_file), "--out", str(tmp_path / "c"), "--merge",
                 "overlap", "--no-cache", "--no-figure", "--process",
                 "primary_drainage,main_imbibition")
    assert r.returncode == 0, r.stderr
    assert "pores (merged)" in r.stdout
    for cmd in (["curves", str(packing_file)], ["network", str(packing_file)]):
        r = granpore(*cmd, "--out", str(tmp_path / "bad"), "--merge", "throat:-2")
        assert r.returncode == 2
        lines = [x for x in r.stderr.splitlines() if x.startswith("granpore:")]
        assert len(lines) == 1 and "--merge" in lines[0] and "throat:-2" in lines[0], r.stderr
        assert "Traceback" not in r.stderr
