"""The command line: clear one-line errors, no tracebacks, exit codes."""

import subprocess
import sys

import pytest


def granpore(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "granpore.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_version():
    r = granpore("--version")
    assert r.returncode == 0 and "granpore" in r.stdout


@pytest.mark.parametrize("body,expect", [
    ("[packing]\nporosity = 1.5\n", "packing.porosity: 1.5, allowed: in (0, 1)"),
    ("[material]\npoisson_ratio = 0.7\n", "material.poisson_ratio: 0.7"),
    ("[packing]\nn_particles = 5\n", "packing.n_particles: 5"),
    ("[material]\nabsorption_ratio = 0.2\n", "material.absorption_ratio: 0.2"),
    ("[packing]\nfoo = 1\n", "packing.foo: unknown key"),
    ("name = [\n", "not valid TOML"),
])
def test_bad_scene_gives_one_line_and_exit_2(tmp_path, body, expect):
    psd = '[material.psd]\nkind = "monodisperse"\nradius = 1e-4\n'
    f = tmp_path / "s.toml"
    f.write_text(body + ("" if "[material]" in body else psd)
                 if "name = [" not in body else body)
    if "[material]" in body:
        f.write_text(body + 'psd = { kind = "monodisperse", radius = 1e-4 }\n')
    for cmd in ("pack", "run"):
        r = granpore(cmd, str(f), "--out", str(tmp_path / "o"))
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr
        assert expect in r.stderr
        assert not (tmp_path / "o" / "packing.dump").exists()


def test_missing_packing_file(tmp_path):
    r = granpore("network", str(tmp_path / "none.dump"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_bad_packing_file(tmp_path):
    f = tmp_path / "p.txt"
    f.write_text("# box 0 0 0 1 1 1\n0.5 0.5 0.5 -1\n")
    r = granpore("network", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "radii[0]" in r.stderr and "Traceback" not in r.stderr
