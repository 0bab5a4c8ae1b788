"""workflows/sweeps_study.py in --quick mode (as CI runs it): LAMMPS packings of Hostun sand
and AGM (300 spheres), the event, step and sweeps protocols, the switch and level tables."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
WF = ROOT / "workflows"
sys.path.insert(0, str(WF))

import sweeps_study as ss  # noqa: E402

from granpore.invasion import SWITCHES  # noqa: E402


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("sweeps")
    r = subprocess.run([sys.executable, str(WF / "sweeps_study.py"), "--quick", "--out",
                        str(base / "out"), "--cache", str(base / "cache")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return base / "out"


@pytest.mark.workflow
def test_quick_outputs(quick_run):
    for name in ("rows.csv", "switch_table.md", "switch_table.csv", "levels_table.csv",
                 "table1_sweeps.csv", "agm_phi.csv", "gap_closed.csv", "sweeps_levels.png",
                 "report.md", "run.json"):
        assert (quick_run / name).is_file(), name
    rows = pd.read_csv(quick_run / "rows.csv")
    assert set(rows.material) == {"hostun", "agm"} and set(rows.boundary) == {"periodic",
                                                                               "walls"}
    assert rows.s_r.between(0, 1).all() and rows.s_max.between(0, 1).all()
    for _, g in rows.groupby(["material", "boundary"]):
        assert set(g.variant) == {"event (exact)", "steps", ss.LABEL_ON,
                                  *(ss.variant_name(s) for s in SWITCHES)}
        assert set(g[g.protocol == "sweeps"].n_levels) == {20, 50}
    # periodic networks have no wall face: that switch is not rerun there; walled ones have
    wf = rows[rows.variant == ss.variant_name("wall_faces_wet")]
    assert wf[wf.boundary == "periodic"].same_by_construction.all()
    assert not wf[wf.boundary == "walls"].same_by_construction.any()
    # granpore's walled networks already count what the authors' code counts
    assert rows[rows.variant == ss.variant_name("walls_outside_saturation")] \
        .same_by_construction.all()
    # the sweeps row at n levels ran more sweeps than levels (at least one per level)
    on = rows[rows.variant == ss.LABEL_ON]
    assert (on.sweeps >= 2 * on.n_levels).all()
    report = (quick_run / "report.md").read_text()
    assert "exact quasi-static answer" in report and "step (5)" in report


def test_cells_and_gap_helpers():
    d = pd.DataFrame({"s_r": [0.1, 0.2], "s_max": [0.5, 0.7], "same_by_construction":
                      [False, False]})
    assert ss.cell(d) == "0.150 ± 0.071 / 0.600 ± 0.141 (2)"
    assert ss.cell(d.iloc[:0]) == "—"
    assert ss.group_label("agm", "walls", 0.3) == "AGM 0.30 walls"
