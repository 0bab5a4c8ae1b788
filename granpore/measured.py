"""Measured retention data: the CSV grammar, unit conversion to SI.

A measured file is comma-separated text. Lines starting with ``#`` are comments; a comment
``# key: value`` (or ``# key = value``) with key ``porosity``, ``dry_bulk_density`` [kg/m^3]
or ``water_density`` [kg/m^3] sets that property of the sample (arguments given to
`read_measured` win). The first other line is the header; it names exactly one suction
column and one water column, and optionally a ``branch`` column:

=================  =========================================================================
column             meaning, converted to
=================  =========================================================================
``suction_pa``     suction [Pa]
``suction_hpa``    suction [hPa] (x 100 Pa)
``suction_kpa``    suction [kPa] (x 1000 Pa)
``suction_cm``     suction head [cm of water] (x 98.0665 Pa; rho_w g = 9806.65 Pa/m)
``suction_m``      suction head [m of water] (x 9806.65 Pa)
``pf``             pF = log10(suction head in cm of water)
``theta``          volumetric water content [m^3/m^3], in [0, 1]
``saturation``     water saturation [-], in [0, 1]
``w_g_per_g``      gravimetric water content [g water / g dry solid]; theta = w rho_b / rho_w
                   with the dry bulk density rho_b [kg/m^3] (required) and the water density
                   rho_w [kg/m^3] (default 1000)
``branch``         ``drainage`` (drying) or ``imbibition`` (wetting); default drainage
=================  =========================================================================

Suctions are >= 0 (a pF of any finite value). Any other column, a missing or non-numeric
value, a value out of range: `MeasuredDataError` naming the file, the line, the column and the
value.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import GranporeError

RHO_W_G = 9806.65          # Pa per m of water (rho_w g, conventional)
SUCTION_TO_PA = {"suction_pa": 1.0, "suction_hpa": 100.0, "suction_kpa": 1000.0,
                 "suction_cm": RHO_W_G / 100.0, "suction_m": RHO_W_G}
SUCTION_COLUMNS = (*SUCTION_TO_PA, "pf")
WATER_COLUMNS = ("theta", "saturation", "w_g_per_g")
BRANCHES = ("drainage", "imbibition")
META_KEYS = ("porosity", "dry_bulk_density", "water_density")


class MeasuredDataError(GranporeError, ValueError):
    """A measured-data file that does not follow the grammar (one line, names the place)."""


@dataclass
class MeasuredData:
    """Measured retention points in SI units.

    pc: suction [Pa]; value: theta [-] (quantity "theta", also from w_g_per_g) or S [-]
    (quantity "saturation"); branch: "drainage" or "imbibition" per point; porosity [-],
    dry_bulk_density and water_density [kg/m^3] as given (None if not).
    """

    pc: np.ndarray
    value: np.ndarray
    quantity: str
    branch: np.ndarray
    source: str = ""
    columns: dict[str, str] = field(default_factory=dict)
    porosity: float | None = None
    dry_bulk_density: float | None = None
    water_density: float = 1000.0
    comments: list[str] = field(default_factory=list)

    @property
    def branches(self) -> list[str]:
        """The branches present (drainage, imbibition), in that order."""
        return [b for b in BRANCHES if np.any(self.branch == b)]

    def points(self, branch: str) -> tuple[np.ndarray, np.ndarray]:
        """(pc [Pa], theta or S) of one branch."""
        k = self.branch == branch
        return self.pc[k], self.value[k]

    def saturation(self, porosity: float | None = None) -> np.ndarray:
        """S of every point: as given, or theta / porosity (the argument, else the file's)."""
        if self.quantity == "saturation":
            return self.value
        phi = porosity if porosity is not None else self.porosity
        if phi is None:
            raise MeasuredDataError(f"{self.source}: porosity: needed to turn theta into "
                                    "saturation (give it, or '# porosity: 0.38' in the file)")
        return self.value / phi

    def describe(self) -> dict[str, Any]:
        """Plain dict describing the data: source, quantity, columns, porosity, densities,
        points per branch, comments."""
        return {"source": self.source, "quantity": self.quantity, "columns": self.columns,
                "porosity": self.porosity, "dry_bulk_density_kg_m3": self.dry_bulk_density,
                "water_density_kg_m3": self.water_density,
                "n_points": {b: int((self.branch == b).sum()) for b in self.branches},
                "comments": self.comments}


def read_measured(path: str | Path, *, porosity: float | None = None,
                  dry_bulk_density: float | None = None,
                  water_density: float | None = None) -> MeasuredData:
    """Read a measured retention CSV (the grammar in the module docstring).

    Parameters
    ----------
    path : str or Path
        The CSV file.
    porosity : float, optional
        The sample's porosity [-] in (0, 1] (bounds theta_s; turns theta into S).
    dry_bulk_density : float, optional
        Dry bulk density [kg/m^3], needed for ``w_g_per_g``.
    water_density : float, optional
        Water density [kg/m^3] for ``w_g_per_g`` (default: the file's, else 1000).

    Returns
    -------
    MeasuredData

    Raises
    ------
    MeasuredDataError, FileNotFoundError
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MeasuredDataError(f"{path}: cannot read ({exc})") from exc
    meta, comments, header, hline, rows = _split_lines(path, lines)
    sc, wc = _data_columns(path, header, hline)
    porosity, rho_b, rho_w = _sample_properties(path, wc, meta, porosity, dry_bulk_density,
                                                water_density)
    if not rows:
        raise MeasuredDataError(f"{path}: no data rows under the header")
    cols = (header, sc, wc, header.index(sc), header.index(wc),
            header.index("branch") if "branch" in header else None)
    pc, val, br = [], [], []
    for no, cells in rows:
        h, w, b = _point(path, no, cells, cols, porosity, rho_b, rho_w)
        pc.append(h)
        val.append(w)
        br.append(b)
    units = {"suction": f"{sc} -> Pa", "water": wc + (" -> theta" if wc == "w_g_per_g" else "")}
    return MeasuredData(pc=np.asarray(pc, float), value=np.asarray(val, float),
                        quantity="saturation" if wc == "saturation" else "theta",
                        branch=np.asarray(br), source=str(path), columns=units,
                        porosity=porosity, dry_bulk_density=rho_b, water_density=rho_w,
                        comments=comments)


def _split_lines(path: Path, lines: list[str]):
    """(meta from '# key: value' comments, comment texts, header cells (lower case), header
    line number, [(line number, cells)] of the data rows)."""
    meta: dict[str, float] = {}
    comments: list[str] = []
    header, hline, rows = None, 0, []
    for no, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            text = line.lstrip("#").strip()
            comments.append(text)
            m = re.match(r"^([A-Za-z_]+)\s*[:=]\s*([^\s#]+)", text)
            if m and m.group(1).lower() in META_KEYS:
                meta[m.group(1).lower()] = _number(m.group(2), path, no, m.group(1).lower())
            continue
        cells = [c.strip() for c in line.split(",")]
        if header is None:
            header = [c.lower() for c in cells]
            hline = no
        else:
            rows.append((no, cells))
    if header is None:
        raise MeasuredDataError(f"{path}: no header line (e.g. 'suction_cm,theta')")
    return meta, comments, header, hline, rows


def _data_columns(path: Path, header: list[str], hline: int) -> tuple[str, str]:
    """The header's suction and water columns (exactly one of each, nothing unknown)."""
    for c in header:
        if c not in (*SUCTION_COLUMNS, *WATER_COLUMNS, "branch"):
            raise MeasuredDataError(
                f"{path}:{hline}: column {c!r}: unknown, allowed one of "
                f"{', '.join(SUCTION_COLUMNS)}; one of {', '.join(WATER_COLUMNS)}; "
                "optional branch")
    if len(set(header)) != len(header):
        raise MeasuredDataError(f"{path}:{hline}: a column appears twice: {','.join(header)}")
    sc = [c for c in header if c in SUCTION_COLUMNS]
    wc = [c for c in header if c in WATER_COLUMNS]
    if len(sc) != 1:
        raise MeasuredDataError(f"{path}:{hline}: suction column: {sc or 'none'}, allowed "
                                f"exactly one of {', '.join(SUCTION_COLUMNS)}")
    if len(wc) != 1:
        raise MeasuredDataError(f"{path}:{hline}: water column: {wc or 'none'}, allowed "
                                f"exactly one of {', '.join(WATER_COLUMNS)}")
    return sc[0], wc[0]


def _sample_properties(path: Path, wc: str, meta: dict, porosity, dry_bulk_density,
                       water_density):
    """(porosity, dry bulk density, water density): the arguments, else the file's comments,
    checked against their ranges (the bulk density only where w_g_per_g needs it)."""
    porosity = porosity if porosity is not None else meta.get("porosity")
    rho_b = dry_bulk_density if dry_bulk_density is not None else meta.get("dry_bulk_density")
    rho_w = water_density if water_density is not None else meta.get("water_density", 1000.0)
    if porosity is not None and not (0 < porosity <= 1):
        raise MeasuredDataError(f"{path}: porosity: {porosity!r}, allowed in (0, 1]")
    if not (500.0 <= rho_w <= 1500.0):
        raise MeasuredDataError(f"{path}: water_density: {rho_w!r}, allowed [500, 1500] kg/m^3")
    if wc == "w_g_per_g":
        if rho_b is None:
            raise MeasuredDataError(f"{path}: w_g_per_g needs the dry bulk density "
                                    "(--dry-bulk-density KG_M3 or '# dry_bulk_density: 1450')")
        if not (50.0 <= rho_b <= 3000.0):
            hint = f" ({rho_b:g} looks like g/cm^3: give {rho_b * 1000:g})" if rho_b < 50 else ""
            raise MeasuredDataError(f"{path}: dry_bulk_density: {rho_b!r}, allowed [50, 3000] "
                                    f"kg/m^3{hint}")
    return porosity, rho_b, rho_w


def _point(path: Path, no: int, cells: list[str], cols, porosity, rho_b, rho_w):
    """One data row as (suction [Pa], theta or S, branch), each value checked."""
    header, sc, wc, ih, iw, ib = cols
    if len(cells) != len(header):
        raise MeasuredDataError(f"{path}:{no}: {len(cells)} values, the header has "
                                f"{len(header)} ({','.join(header)})")
    h = _number(cells[ih], path, no, sc)
    w = _number(cells[iw], path, no, wc)
    if sc == "pf":
        h = 10.0 ** h * SUCTION_TO_PA["suction_cm"]
    else:
        if h < 0:
            raise MeasuredDataError(f"{path}:{no}: {sc}: {cells[ih]}, allowed >= 0 "
                                    "(suction, positive when unsaturated)")
        h *= SUCTION_TO_PA[sc]
    if wc == "w_g_per_g":
        if w < 0:
            raise MeasuredDataError(f"{path}:{no}: w_g_per_g: {cells[iw]}, allowed >= 0")
        w = w * rho_b / rho_w
        if w > 1:
            raise MeasuredDataError(f"{path}:{no}: w_g_per_g: {cells[iw]} gives theta = "
                                    f"{w:.4g} > 1 with dry bulk density {rho_b:g} kg/m^3")
    elif not (0 <= w <= 1):
        raise MeasuredDataError(f"{path}:{no}: {wc}: {cells[iw]}, allowed in [0, 1]"
                                + (" (a percentage? divide by 100)" if w > 1 else ""))
    if porosity is not None and wc != "saturation" and w > porosity + 1e-9:
        raise MeasuredDataError(f"{path}:{no}: theta = {w:.4g} exceeds the porosity "
                                f"{porosity:g}")
    b = "drainage"
    if ib is not None:
        b = cells[ib].lower()
        b = {"drying": "drainage", "wetting": "imbibition"}.get(b, b)
        if b not in BRANCHES:
            raise MeasuredDataError(f"{path}:{no}: branch: {cells[ib]!r}, allowed "
                                    "drainage (drying) or imbibition (wetting)")
    return h, w, b


def _number(text: str, path: Path, no: int, col: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise MeasuredDataError(f"{path}:{no}: {col}: {text!r}, allowed a number") from None
    if not math.isfinite(v):
        raise MeasuredDataError(f"{path}:{no}: {col}: {text!r}, allowed a finite number")
    return v
