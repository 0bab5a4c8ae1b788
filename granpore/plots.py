"""Figures: Pc-S curves with their Van Genuchten fits; collapse plots (P* = alpha Pc vs S_e)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._atomic import atomic_path

COLOURS = {"primary_drainage": "#c0392b", "main_drainage": "#e67e22",
           "primary_imbibition": "#2471a3", "main_imbibition": "#17a589"}


def _figure(figsize: tuple[float, float], dpi: int):
    """A matplotlib Figure on an Agg canvas, without pyplot (no GUI backend, no global figure
    manager; about a third less import time)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def plot_curves(curves: dict, fits: dict, path: str | Path, title: str = "",
                processes: list[str] | None = None, measured: dict | None = None) -> Path:
    """Draw `curves_figure` and save it atomically as PNG.

    Parameters
    ----------
    curves : dict of str to granpore.invasion.Curve
        Simulated curves by process name; Pc in Pa.
    fits : dict of str to granpore.vangenuchten.VGFit
        Van Genuchten fits by process name (a missing name draws no fit).
    path : str or Path
        The PNG to write (a temporary name, then renamed).
    title : str
        Axes title (the scene's name).
    processes : list of str, optional
        Which of `curves` to draw, in this order (default: all).
    measured : dict, optional
        A `granpore.compare.compare_scene` result: measured points and their fits.

    Returns
    -------
    Path
        `path`.
    """
    fig = curves_figure(curves, fits, title=title, processes=processes, measured=measured)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def curves_figure(curves: dict, fits: dict, title: str = "",
                  processes: list[str] | None = None, measured: dict | None = None):
    """The Pc-S figure: saturation S [-] on x, capillary pressure Pc [Pa] on a log y axis;
    simulated event curves as steps, Van Genuchten fits dashed, measured points (a
    `granpore.compare.compare_scene` result) as open markers with their fits dotted.
    Arguments as in `plot_curves`; returns a matplotlib Figure (one Axes)."""
    from .vangenuchten import van_genuchten

    fig = _figure((6.0, 4.5), 130)
    ax = fig.subplots()
    procs = processes or list(curves)
    pcs = []
    for proc in procs:
        c = curves[proc]
        col = COLOURS.get(proc, None)
        ok = np.isfinite(c.pc) & (c.pc > 0)
        ax.step(c.saturation[ok], c.pc[ok], where="post", color=col, lw=1.4,
                label=proc.replace("_", " "))
        pcs.append(c.pc[ok])
        fit = fits.get(proc)
        if fit is not None:
            lo, hi = np.nanmin(c.pc[ok]), np.nanmax(c.pc[ok])
            p = np.geomspace(lo / 1.5, hi * 1.5, 300)
            ax.plot(van_genuchten(p, fit.alpha, fit.n, fit.s_r, fit.s_max), p, "--", color=col,
                    lw=1.0, label=f"VG fit: α={fit.alpha:.3g} 1/Pa, n={fit.n:.3g}")
    for b, (mpc, ms) in (measured or {}).get("points", {}).items():
        col = "#7d3c98" if b == "drainage" else "#117a65"
        ok = mpc > 0
        ax.plot(ms[ok], mpc[ok], "o" if b == "drainage" else "s", mfc="none", color=col, ms=4,
                label=f"measured, {b}")
        pcs.append(mpc[ok])
        mf = measured.get("fits", {}).get(b, {}).get("van_genuchten")
        if mf is not None and ok.any():
            p = np.geomspace(mpc[ok].min() / 1.5, mpc[ok].max() * 1.5, 300)
            ax.plot(mf.predict(p), p, ":", color=col, lw=1.2,
                    label=f"measured VG: α={mf.params['alpha']:.3g} 1/Pa, n={mf.params['n']:.3g}")
    ax.set_yscale("log")
    ax.set_xlim(0, 1)
    if pcs:
        allpc = np.concatenate(pcs)
        ax.set_ylim(np.min(allpc) / 2, np.max(allpc) * 2)
    ax.set_xlabel("water saturation S [-]")
    ax.set_ylabel("capillary pressure $P_c$ [Pa]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper right")
    # fixed margins that fit the labels of this layout (tight_layout costs a second draw)
    fig.subplots_adjust(left=0.155, right=0.96, bottom=0.11, top=0.93)
    return fig
