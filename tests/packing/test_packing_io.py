"""Packing container, LAMMPS dump and x y z r files, ASE interchange, bad files."""

import ase.io
import numpy as np
import pytest

from granpore.packing import Packing, PackingError, PackingFileError, read_packing
from granpore.packing.io import read_dump, read_xyzr, write_dump, write_packing, write_xyzr


def random_packing(n=50, seed=0, periodic=(True, True, True)):
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-1e-3, 0.0, 2e-3]), np.array([1e-3, 3e-3, 5e-3])
    pos = lo + rng.random((n, 3)) * (hi - lo)
    return Packing(pos, rng.uniform(1e-4, 3e-4, n), lo, hi, periodic, {"seed": seed})


def test_dump_round_trip_is_exact(tmp_path):
    p = random_packing(periodic=(True, True, False))
    path = write_dump(p, tmp_path / "a.dump")
    q = read_dump(path)
    np.testing.assert_array_equal(q.positions, p.positions)
    np.testing.assert_array_equal(q.radii, p.radii)
    np.testing.assert_array_equal(q.lower, p.lower)
    assert q.periodic == (True, True, False)


def test_ase_reads_our_dump_with_radii(tmp_path):
    p = random_packing()
    write_dump(p, tmp_path / "a.dump")
    atoms = ase.io.read(tmp_path / "a.dump", format="lammps-dump-text")
    np.testing.assert_allclose(atoms.get_positions(), p.positions, rtol=1e-12)
    np.testing.assert_allclose(atoms.arrays["v_radius"], p.radii, rtol=1e-12)
    np.testing.assert_allclose(atoms.get_celldisp().ravel(), p.lower)
    q = Packing.from_ase(atoms)
    np.testing.assert_allclose(q.radii, p.radii, rtol=1e-12)
    np.testing.assert_allclose(q.upper, p.upper, rtol=1e-12)


def test_ase_round_trip_and_lattice_input():
    from ase.build import bulk

    atoms = bulk("Cu", "fcc", a=2.0, cubic=True).repeat(2)
    p = Packing.from_ase(atoms, radii=np.sqrt(2) / 2)
    assert p.n == 32
    assert p.nominal_porosity == pytest.approx(1 - np.pi / (3 * np.sqrt(2)), rel=1e-12)
    q = Packing.from_ase(p.to_ase())
    np.testing.assert_allclose(q.positions, p.positions)
    np.testing.assert_allclose(q.radii, p.radii)


def test_xyzr_round_trip(tmp_path):
    p = random_packing(periodic=(True, False, True))
    write_xyzr(p, tmp_path / "a.txt")
    q = read_packing(tmp_path / "a.txt")
    np.testing.assert_array_equal(q.positions, p.positions)
    np.testing.assert_array_equal(q.radii, p.radii)
    assert q.periodic == (True, False, True)


def test_xyzr_is_non_periodic_unless_stated(tmp_path):
    f = tmp_path / "b.txt"
    f.write_text("# box 0 0 0 1 1 1\n0.5 0.5 0.5 0.1\n")
    assert read_xyzr(f).periodic == (False, False, False)


def test_metadata_json_beside_dump(tmp_path):
    p = random_packing()
    p.metadata = {"porosity_nominal": 0.4}
    write_packing(p, tmp_path / "x.dump")
    assert read_packing(tmp_path / "x.dump").metadata["porosity_nominal"] == 0.4


@pytest.mark.parametrize("content,msg", [
    ("# box 0 0 0 1 1 1\n0.5 0.5 0.5 -0.1\n", "radii"),
    ("# box 0 0 0 1 1 1\n0.5 0.5 0.5 0\n", "radii"),
    ("# box 0 0 0 1 1 1\n0.5 nan 0.5 0.1\n", "NaN"),
    ("# box 0 0 0 1 1 1\n1.5 0.5 0.5 0.1\n", "outside the box"),
    ("0.5 0.5 0.5 0.1\n", "missing header"),
    ("# box 0 0 0 1 1 1\n0.5 0.5 0.1\n", "expected 4 numbers"),
    ("# box 0 0 0 1 1\n0.5 0.5 0.5 0.1\n", "box needs 6"),
    ("# box 0 0 0 -1 1 1\n0.5 0.5 0.5 0.1\n", "upper"),
])
def test_bad_xyzr_files(tmp_path, content, msg):
    f = tmp_path / "bad.txt"
    f.write_text(content)
    with pytest.raises(PackingFileError, match=msg):
        read_packing(f)


def test_truncated_dump(tmp_path):
    p = random_packing()
    write_dump(p, tmp_path / "a.dump")
    lines = (tmp_path / "a.dump").read_text().splitlines()
    (tmp_path / "t.dump").write_text("\n".join(lines[:-5]) + "\n")
    with pytest.raises(PackingFileError, match="truncated"):
        read_packing(tmp_path / "t.dump")


def test_dump_without_radius(tmp_path):
    f = tmp_path / "n.dump"
    f.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp pp\n"
                 "0 1\n0 1\n0 1\nITEM: ATOMS id type x y z\n1 1 0.5 0.5 0.5\n")
    with pytest.raises(PackingFileError, match="no radius column"):
        read_packing(f)


def test_missing_file(tmp_path):
    with pytest.raises(PackingFileError, match="no such file"):
        read_packing(tmp_path / "nothing.dump")


def test_write_is_atomic(tmp_path, monkeypatch):
    p = random_packing()
    target = tmp_path / "a.dump"
    write_dump(p, target)
    before = target.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "column_stack", boom)
    with pytest.raises(RuntimeError):
        write_dump(p, target)
    assert target.read_bytes() == before            # old file intact
    assert [x.name for x in tmp_path.iterdir()] == ["a.dump"]  # no temp left behind


def test_packing_validation_messages():
    with pytest.raises(PackingError, match=r"radii\[1\]"):
        Packing(np.zeros((2, 3)), [1.0, -1.0], [-1] * 3, [1] * 3)
    with pytest.raises(PackingError, match="not finite"):
        Packing(np.full((1, 3), np.nan), [1.0], [-1] * 3, [1] * 3)
    with pytest.raises(PackingError, match=r"shape"):
        Packing(np.zeros((2, 2)), [1.0, 1.0], [-1] * 3, [1] * 3)


def test_written_files_get_umask_permissions(tmp_path):
    import os
    import stat

    p = write_dump(random_packing(), tmp_path / "perm.dump")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask


def test_write_json_plain_data_and_no_nan(tmp_path):
    """numpy scalars/arrays, tuples, dataclasses and paths become plain JSON; NaN and inf,
    which JSON cannot hold, become null (json.loads would otherwise fail on a strict reader)."""
    import dataclasses
    import json

    from granpore._atomic import write_json

    @dataclasses.dataclass
    class K:
        name: str
        values: tuple

    data = {1: np.float64(0.5), "a": np.arange(3), "t": (np.int64(2), float("nan")),
            "k": K("x", (1.0, float("inf"))), "p": tmp_path}
    write_json(tmp_path / "m.json", data)
    back = json.loads((tmp_path / "m.json").read_text())
    assert back == {"1": 0.5, "a": [0, 1, 2], "t": [2, None],
                    "k": {"name": "x", "values": [1.0, None]}, "p": str(tmp_path)}
