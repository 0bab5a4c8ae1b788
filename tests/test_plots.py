"""Figures (granpore.plots): the Pc-S figure holds the simulated steps, the Van Genuchten fits
from their closed form and the measured points, on the documented axes; the PNG written to
disk is a real image of the figure's size. Content is checked through the figure's artists,
not pixels.

Van Genuchten (1980): S = S_r + (S_max - S_r) (1 + (alpha Pc)^n)^-(1 - 1/n)."""

import struct

import numpy as np
import pytest

from granpore.invasion import run_processes
from granpore.network import build_network
from granpore.network.testing import random_packing
from granpore.plots import curves_figure, plot_curves
from granpore.retention import fit_models
from granpore.vangenuchten import fit_van_genuchten

PROCS = ("primary_drainage", "main_imbibition")


def vg(pc, alpha, n, s_r, s_max):
    return s_r + (s_max - s_r) * (1.0 + (alpha * pc) ** n) ** -(1.0 - 1.0 / n)


@pytest.fixture(scope="module")
def simulated():
    net = build_network(random_packing(300, porosity=0.40, mean_radius=1e-4, seed=5))
    curves = run_processes(net, PROCS)
    return curves, {p: fit_van_genuchten(curves[p]) for p in PROCS}


@pytest.fixture(scope="module")
def measured():
    """Noise-free points of a known Van Genuchten drainage curve and their fit."""
    pc = np.geomspace(200.0, 2e4, 25)
    s = vg(pc, 1.0e-3, 3.0, 0.1, 0.95)
    fit = fit_models(pc, s, ["van_genuchten"], upper=1.0, quantity="saturation")
    return {"points": {"drainage": (pc, s)},
            "fits": {"drainage": {"van_genuchten": fit["fits"]["van_genuchten"]}}}


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_figure_holds_the_curves_the_fits_and_the_measured_points(simulated, measured):
    curves, fits = simulated
    fig = curves_figure(curves, fits, title="scene x", measured=measured)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log" and ax.get_xlim() == (0.0, 1.0)
    assert "S" in ax.get_xlabel() and "[Pa]" in ax.get_ylabel()
    assert ax.get_title() == "scene x"
    lines = _lines(ax)
    every_pc = []
    for proc in PROCS:
        c, f = curves[proc], fits[proc]
        step = lines[proc.replace("_", " ")]
        np.testing.assert_array_equal(step.get_xdata(), c.saturation)
        np.testing.assert_array_equal(step.get_ydata(), c.pc)
        every_pc.append(c.pc)
        (fit_line,) = [ln for lab, ln in lines.items()
                       if lab.startswith("VG fit") and f"{f.alpha:.3g}" in lab
                       and ln.get_color() == step.get_color()]
        p = fit_line.get_ydata()
        assert p.min() < c.pc.min() and p.max() > c.pc.max()      # spans the curve
        np.testing.assert_allclose(fit_line.get_xdata(), vg(p, f.alpha, f.n, f.s_r, f.s_max),
                                   rtol=1e-12)
    pts = lines["measured, drainage"]
    mpc, ms = measured["points"]["drainage"]
    np.testing.assert_array_equal(pts.get_xdata(), ms)
    np.testing.assert_array_equal(pts.get_ydata(), mpc)
    (mfit,) = [ln for lab, ln in lines.items() if lab.startswith("measured VG")]
    # the fit of noise-free points is the curve they were drawn from
    np.testing.assert_allclose(mfit.get_xdata(), vg(mfit.get_ydata(), 1.0e-3, 3.0, 0.1, 0.95),
                               atol=1e-6)
    lo, hi = ax.get_ylim()
    allpc = np.concatenate(every_pc + [mpc])
    assert lo < allpc.min() and hi > allpc.max()
    assert len(ax.get_legend().get_texts()) == len(lines)


def test_processes_choose_and_order_what_is_drawn(simulated):
    curves, fits = simulated
    (ax,) = curves_figure(curves, {}, processes=["main_imbibition"]).axes
    assert [ln.get_label() for ln in ax.get_lines()] == ["main imbibition"]


def test_png_on_disk_is_the_figure(tmp_path, simulated, measured):
    curves, fits = simulated
    path = plot_curves(curves, fits, tmp_path / "pcs.png", title="t", measured=measured)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    fig = curves_figure(curves, fits)
    w_in, h_in = fig.get_size_inches()
    assert (width, height) == (round(w_in * fig.dpi), round(h_in * fig.dpi))
    assert len(data) > 20_000                     # lines, text and legend, not a blank canvas
    assert [p.name for p in tmp_path.iterdir()] == ["pcs.png"]     # no temporary left
