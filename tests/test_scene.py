"""Scene loading, validation messages and hashing."""

import pytest

from granpore.scene import DATA_DIR, SceneError, from_dict, load_scene


@pytest.mark.parametrize("name", ["agm_phi030_q20", "hostun_phi039", "tiny"])
def test_example_scenes_load(name):
    s = load_scene(DATA_DIR / "scenes" / f"{name}.toml")
    assert s.name == name
    r = s.sample_radii(500)
    assert r.min() > 0


@pytest.mark.parametrize("key,value,allowed", [
    ("material.absorption_ratio", 0.5, ">= 1"),
    ("packing.porosity", 1.2, "(0, 1)"),
    ("packing.porosity", 0.0, "(0, 1)"),
    ("packing.n_particles", 10, ">= 20"),
    ("packing.n_particles", 100.5, "integer"),
    ("material.poisson_ratio", 0.6, "(-1, 0.5]"),
    ("material.poisson_ratio", -1.0, "(-1, 0.5]"),
    ("material.psd.mean", -1e-4, "> 0"),
    ("material.psd.min_radius", -1e-6, "> 0"),
    ("material.youngs_modulus", "1e5", "> 0"),
    ("packing.pressure", float("inf"), "> 0"),
    ("invasion.preset", "lbm", "paper, yade or grains"),
    ("invasion.processes", ["drainage"], "primary_drainage"),
    ("seed", -1, "integer"),
])
def test_bad_values_name_key_value_and_range(make_scene, key, value, allowed):
    with pytest.raises(SceneError) as err:
        make_scene(**{key: value})
    msg = str(err.value)
    assert key in msg and repr(value) in msg and allowed in msg


def test_poisson_half_is_valid(make_scene):
    assert make_scene(**{"material.poisson_ratio": 0.5}).material["poisson_ratio"] == 0.5


def test_unknown_keys_are_rejected(make_scene):
    with pytest.raises(SceneError, match="packing.porosty: unknown key"):
        make_scene(**{"packing.porosty": 0.3})
    with pytest.raises(SceneError, match="colour: unknown key"):
        make_scene(colour="red")


def test_missing_cutoff_is_explained():
    d = {"material": {"psd": {"kind": "normal", "mean": 1e-4, "sd": 2e-5}}}
    with pytest.raises(SceneError, match="min_radius: missing.*time step"):
        from_dict(d)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("name = \n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(p)
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "nope.toml")


def test_hash_is_stable_and_content_based(make_scene):
    a, b = make_scene(), make_scene(name="other", description="x")
    assert a.hash() == b.hash()                      # name/description not hashed
    assert make_scene(seed=4).hash() != a.hash()
    assert len(a.hash()) == 16 and a.hash() == make_scene().hash()
    # int and float spellings of the same value hash alike
    assert (make_scene(**{"packing.pressure": 500}).hash()
            == make_scene(**{"packing.pressure": 500.0}).hash())


def test_stage_hashes_depend_on_exactly_their_inputs(make_scene):
    a = make_scene()
    g = make_scene(**{"invasion.surface_tension": 0.05})
    assert g.stage_hash("invasion") == a.stage_hash("invasion")   # gamma only rescales Pc
    assert g.hash() != a.hash()
    p = make_scene(**{"invasion.preset": "yade"})
    assert p.stage_hash("network") == a.stage_hash("network")
    assert p.stage_hash("invasion") != a.stage_hash("invasion")
    n = make_scene(**{"packing.porosity": 0.35})
    assert n.stage_hash("packing") != a.stage_hash("packing")
    assert n.stage_hash("network") != a.stage_hash("network")


def test_toml_round_trip(tmp_path):
    a = load_scene(DATA_DIR / "scenes" / "hostun_phi039.toml")
    p = tmp_path / "s.toml"
    p.write_text(a.to_toml().replace('"hostun_psd.csv"', f'"{DATA_DIR / "hostun_psd.csv"}"'))
    b = load_scene(p)
    assert b.hash() == a.hash()


def test_replace_validates(make_scene):
    a = make_scene()
    b = a.replace(**{"packing.porosity": 0.3})
    assert b.packing["porosity"] == 0.3 and a.packing["porosity"] == 0.42
    with pytest.raises(SceneError, match="packing.porosity"):
        a.replace(**{"packing.porosity": 3.0})


def test_sieve_file_resolution_and_hash_by_content(tmp_path):
    src = (DATA_DIR / "hostun_psd.csv").read_text()
    (tmp_path / "mine.csv").write_text(src)
    d = {"material": {"psd": {"kind": "sieve", "file": "mine.csv"}}}
    (tmp_path / "s.toml").write_text(
        '[material.psd]\nkind = "sieve"\nfile = "mine.csv"\n')
    s1 = load_scene(tmp_path / "s.toml")
    s2 = from_dict({"material": {"psd": {"kind": "sieve", "file": "hostun_psd.csv"}}})
    assert s1.hash() == s2.hash()
    with pytest.raises(SceneError, match="no such file"):
        from_dict({"material": {"psd": {"kind": "sieve", "file": "none.csv"}}})
    del d


def test_scene_reference_doc_is_current():
    from pathlib import Path

    from granpore.scene import schema_markdown

    doc = Path(__file__).resolve().parent.parent / "docs" / "scene_reference.md"
    assert doc.read_text() == schema_markdown(), \
        "docs/scene_reference.md is stale: python -m granpore.scene > docs/scene_reference.md"


def test_pc_grid_enters_the_invasion_hash_only_for_the_step_protocol(make_scene):
    a = make_scene()
    b = make_scene(**{"invasion.pc_steps": 25})
    assert a.stage_hash("invasion") == b.stage_hash("invasion")
    a = make_scene(**{"invasion.protocol": "steps"})
    b = make_scene(**{"invasion.protocol": "steps", "invasion.pc_steps": 25})
    assert a.stage_hash("invasion") != b.stage_hash("invasion")
