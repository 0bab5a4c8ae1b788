"""workflows/cooperative_study.py in --quick mode (as CI runs it): LAMMPS packings of Hostun
sand and equal spheres (300 each), every mechanism variant unmerged and merged, the grains
preset, the table and both figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

WF = Path(__file__).resolve().parents[2] / "workflows"


@pytest.mark.workflow
def test_quick_outputs(tmp_path):
    r = subprocess.run([sys.executable, str(WF / "cooperative_study.py"), "--quick", "--out",
                        str(tmp_path / "out"), "--cache", str(tmp_path / "cache")],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    out = tmp_path / "out"
    for name in ("rows.csv", "coop_table.md", "coop_table.csv", "coop_smax.png",
                 "coop_hostun.png", "coop_hostun_curves.csv", "coop_summary.md", "run.json"):
        assert (out / name).is_file(), name
    rows = pd.read_csv(out / "rows.csv")
    assert set(rows.group) == {"Hostun periodic", "beads periodic"}
    assert len(rows) == 2 * 11
    for _, g in rows.groupby("group"):
        v = g.set_index("variant")
        for name in ("unit d", "overlap:1 d", "grains"):
            assert v.loc[name, "snap_off"] > 0
        for name in ("unit none", "unit c", "overlap:1 none"):
            assert v.loc[name, "snap_off"] == 0
        # (b) coincides with (a) at a zero contact angle: it acts only at theta_a > 0
        assert v.loc["grains", "filled_by_b"] == 0
        # drainage does not see the imbibition mechanisms
        assert v.loc["unit all", "s_r"] == v.loc["unit none", "s_r"]
    assert ((rows.s_max > 0) & (rows.s_max <= 1)).all()
