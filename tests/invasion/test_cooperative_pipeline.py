"""Cooperative imbibition from the scene file, the pipeline and the command line: the
`[invasion] cooperative` key, the `grains` preset (MS-P drainage, merged pores, every
mechanism), hashes unchanged without cooperation, `--cooperative` on `granpore run|curves`."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from granpore.cache import StageCache
from granpore.network.testing import random_packing
from granpore.packing.io import write_xyzr
from granpore.pipeline import run_scene
from granpore.scene import SceneError, cooperative_mechanisms, from_dict, load_scene, merge_label


def granpore(*args):
    return subprocess.run([sys.executable, "-m", "granpore.cli", *args], capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def packing_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("pk")
    return write_xyzr(random_packing(300, porosity=0.40, seed=7), d / "pk.xyzr")


def scene_for(packing_file, **inv):
    raw = {"name": "c", "material": {"psd": {"kind": "monodisperse", "radius": 1e-4}},
           "packing": {"file": str(packing_file)},
           "invasion": {"processes": ["primary_drainage", "main_imbibition"], **inv}}
    return from_dict(raw)


def test_scene_key_preset_and_hashes():
    tiny = load_scene("tiny")
    assert cooperative_mechanisms(tiny) == ()
    # no cooperation: every hash is the one of before the key existed
    for v in ("none", "preset"):
        s = tiny.replace(**{"invasion.cooperative": v})
        assert s.hash() == tiny.hash() and s.stage_hash("invasion") == \
            tiny.stage_hash("invasion")
    on = tiny.replace(**{"invasion.cooperative": "d,c"})
    assert cooperative_mechanisms(on) == ("c", "d")
    assert on.stage_hash("invasion") != tiny.stage_hash("invasion")
    assert on.stage_hash("network") == tiny.stage_hash("network")
    g = tiny.replace(**{"invasion.preset": "grains"})
    assert cooperative_mechanisms(g) == ("b", "c", "d")
    assert merge_label(g) == "overlap:1"               # the preset's merge
    kept = g.replace(**{"network.merge": "none"})
    assert merge_label(kept) == "none"                 # a scene's own merge wins
    assert cooperative_mechanisms(g.replace(**{"invasion.cooperative": "none"})) == ()
    raw = {"material": {"psd": {"kind": "monodisperse", "radius": 1e-4}},
           "invasion": {"preset": "grains"}, "network": {"merge": "throat:0.9"}}
    assert merge_label(from_dict(raw)) == "throat:0.9"


@pytest.mark.parametrize("bad,words", [
    ({"cooperative": "e"}, ["invasion.cooperative", "'e'", "b, c, d"]),
    ({"cooperative": "all", "protocol": "steps"}, ["invasion.cooperative", "event protocol"]),
    ({"preset": "grains", "protocol": "sweeps"}, ["grains", "event protocol"]),
])
def test_bad_scene_values_name_the_key(bad, words):
    raw = {"material": {"psd": {"kind": "monodisperse", "radius": 1e-4}}, "invasion": bad}
    with pytest.raises(SceneError) as e:
        from_dict(raw)
    for w in words:
        assert w in str(e.value)


def test_pipeline_runs_and_caches_cooperative_curves(packing_file, tmp_path):
    cache = StageCache(tmp_path / "cache")
    plain = run_scene(scene_for(packing_file), cache=cache, figure=False)
    coop = run_scene(scene_for(packing_file, cooperative="all"), tmp_path / "o", cache=cache,
                     figure=False)
    assert coop.cached["network"] and not coop.cached["invasion"]
    im = coop.curves["main_imbibition"]
    assert im.stats["cooperative"] == "b,c,d" and im.stats["snap_off"] > 0
    assert im.throat_water is not None and im.throat_water.sum() == im.stats["snap_off"]
    # drainage is untouched by the imbibition mechanisms
    np.testing.assert_array_equal(coop.curves["primary_drainage"].saturation,
                                  plain.curves["primary_drainage"].saturation)
    again = run_scene(scene_for(packing_file, cooperative="all"), cache=cache, figure=False)
    assert again.cached["invasion"]
    np.testing.assert_array_equal(again.curves["main_imbibition"].saturation, im.saturation)
    assert (tmp_path / "o" / "main_imbibition.csv").is_file()
    g = run_scene(scene_for(packing_file, preset="grains"), cache=cache, figure=False)
    assert g.network.merged and g.curves["main_imbibition"].stats["cooperative"] == "b,c,d"
    assert g.network.throat_radius_msp is not None


def test_geometry_is_a_cached_stage(packing_file, tmp_path):
    """The cooperative geometry is cached under the network's key, the mechanisms and the
    advancing angle: an invasion that runs again on the same network (ring water switched
    on here) reads it back, and its curves are those computed with a fresh geometry, bit for
    bit; another angle computes its own. `plan` shows the stage."""
    from granpore.pipeline import plan

    cache = StageCache(tmp_path / "cache")
    first = run_scene(scene_for(packing_file, cooperative="all"), cache=cache, figure=False)
    assert first.cached["geometry"] is False and first.cached["invasion"] is False
    ring = scene_for(packing_file, cooperative="all", ring_water=True)
    rows = {r["stage"]: r for r in plan(ring, cache)}
    assert rows["geometry"]["status"] == "cached" and rows["invasion"]["status"] == "run"
    again = run_scene(ring, cache=cache, figure=False)
    assert again.cached["geometry"] is True and again.cached["invasion"] is False
    fresh = run_scene(ring, cache=False, figure=False)
    for p in ("primary_drainage", "main_imbibition"):
        np.testing.assert_array_equal(again.curves[p].saturation, fresh.curves[p].saturation)
        np.testing.assert_array_equal(again.curves[p].pc, fresh.curves[p].pc)
    assert {r["stage"]: r["status"] for r in plan(ring, cache)}["geometry"] == "skip"
    raw = {"name": "c", "material": {"psd": {"kind": "monodisperse", "radius": 1e-4},
                                     "advancing_angle_deg": 20.0},
           "packing": {"file": str(packing_file)},
           "invasion": {"processes": ["primary_drainage", "main_imbibition"],
                        "cooperative": "all"}}
    other = run_scene(from_dict(raw), cache=cache, figure=False)
    assert other.cached["geometry"] is False
    assert "geometry" not in run_scene(scene_for(packing_file), cache=cache,
                                       figure=False).cached


def test_cli_cooperative_option(packing_file, tmp_path):
    r = granpore("curves", str(packing_file), "--out", str(tmp_path / "c"), "--no-cache",
                 "--no-figure", "--cooperative", "c,d", "--process",
                 "primary_drainage,main_imbibition")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "c" / "main_imbibition.csv").is_file()
    r = granpore("curves", str(packing_file), "--out", str(tmp_path / "g"), "--no-cache",
                 "--no-figure", "--preset", "grains", "--process",
                 "primary_drainage,main_imbibition")
    assert r.returncode == 0, r.stderr
    assert "pores (merged)" in r.stdout
    for args in (["--cooperative", "q"], ["--cooperative", "all", "--protocol", "steps"]):
        r = granpore("curves", str(packing_file), "--out", str(tmp_path / "bad"), *args)
        assert r.returncode == 2, r.stderr
        lines = [x for x in r.stderr.splitlines() if x.startswith("granpore:")]
        assert len(lines) == 1 and "cooperative" in lines[0], r.stderr
        assert "Traceback" not in r.stderr
