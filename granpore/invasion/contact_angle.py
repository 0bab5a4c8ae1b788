"""Contact angles: a receding angle theta_r for drainage, an advancing angle theta_a for imbibition.

Both are measured through the water (the wetting phase), in degrees, 0 <= theta < 90 (a
water-wet solid; 0, the default, is perfect wetting and reproduces the zero-angle curves bit
for bit). Where they enter (``Convention.receding_angle_deg`` / ``advancing_angle_deg``, set
by the ``receding_angle_deg`` / ``advancing_angle_deg`` arguments of `drainage`,
`imbibition` and `run_processes`, the scene keys ``material.receding_angle_deg`` /
``material.advancing_angle_deg`` and the CLI options ``--receding-angle`` /
``--advancing-angle``):

drainage, inscribed throat radius (``paper``)
    Pc >= c_d gamma cos(theta_r) / r_ij (c_d = 2: Pc = 2 gamma cos(theta_r) / r_ij);
    a body criterion (``drainage_body``) takes the same factor, c_d gamma cos(theta_r) / r_j.
drainage, MS-P throat radius (``yade``)
    Pc >= c_d gamma / R(theta_r), R(theta_r) the MS-P meniscus radius at theta_r: the
    force balance A_nw = R (L_nw + cos(theta_r) L_ns) on the throat cross-section with corner
    menisci that meet the grains at theta_r (derivation: `network.geometry._msp_balance_angle`;
    Princen 1969, Mason & Morrow 1991). The angle is inside R, not a cos factor on top:
    only the grain perimeter L_ns carries cos(theta_r), so R grows more slowly than
    1 / cos(theta_r) (three touching equal spheres: R(30 deg) / R(0) = 1.097 against
    1 / cos 30 deg = 1.155) and the MS-P entry pressure falls less than the tube rule's.
    Walled throats (a wall in the face), whose MS-P radius is r_ij / 2 by convention, take
    r_ij / (2 cos(theta_r)).
imbibition (every preset)
    Pc <= c_i gamma cos(theta_a) / R with the preset's R (max(r_i, r_ij) or r_i).

Decision (where theta_r enters the MS-P radius): thresholds are kept in units of Pc / gamma
(`conventions.directed_thresholds`), so a cos factor is applied there; the MS-P radius,
however, needs the throat's cross-section geometry, which only the network stage has. It is
therefore computed at theta_r in the network stage (``build_network(..., msp=True,
receding_angle_deg=theta_r)``); the network records the angle in its metadata
(``msp_receding_angle_deg``, written only when it is not 0, so zero-angle networks are the
same files as before), and an MS-P drainage at another angle is refused with a message naming
both angles instead of using the wrong radii. In the pipeline the angle joins the network's
cache key only when it is not 0 and MS-P radii are built, and the invasion key only when an
angle is not 0: every existing cache key is unchanged.

What 2 gamma cos(theta) / r ignores in sphere packings. It is the entry pressure of a
cylindrical tube of radius r whose wall is parallel to the tube axis, so that the meniscus
meets the wall at the contact angle theta itself. In a throat between spheres the wall is
not parallel to the flow: the meniscus's contact line sits on a curved wall (converging
towards the throat, diverging beyond it), and what sets its curvature is theta plus the local
inclination psi of the wall to the axis (the Purcell toroid effect; Purcell 1950, Trans. AIME
189:369-371; Mason & Morrow 1994, "Effect of contact angle on capillary displacement
curvatures in pore throats formed by spheres", J. Colloid Interface Sci. 168:130-141). For a
toroidal throat of neck radius r and wall radius R_g the meniscus at filling angle psi has
Pc = 2 gamma cos(theta + psi) / (r + R_g (1 - cos psi)), and the extreme over psi is the
entry (drainage) or the filling (imbibition) pressure. Consequences:

* drainage: the maximum of Pc over psi lies on the converging side (between psi = -theta
  and the neck), not at the neck, and it exceeds 2 gamma cos(theta_r) / r: the receding
  angle lowers the entry pressure less than cos(theta_r) says (at theta_r = 0 both agree,
  the maximum is at the neck). The tube rule underestimates drainage entry pressures at
  theta_r > 0;
* imbibition: where the wall diverges (from a throat into a pore body) the effective angle
  theta_a + psi is larger than theta_a, so the filling pressure falls faster than
  cos(theta_a), and once theta_a + psi reaches 90 degrees somewhere on the way water does
  not advance by piston flow at any Pc > 0 (in sphere packs the wall turns by tens of
  degrees, so this happens well below theta_a = 90 degrees). The tube rule overestimates
  imbibition pressures at theta_a > 0, and with them how much water imbibes.

granpore applies the tube rule as stated (the MS-P radius is a cross-section balance and
ignores the wall slope along the axis in the same way): at large angles its imbibition
pressures are upper bounds and its drainage entry pressures lower bounds.
"""

from __future__ import annotations

import math

ANGLE_FIELDS = ("receding_angle_deg", "advancing_angle_deg")
ALLOWED = "an angle in [0, 90) degrees (through the water; 0 = perfectly wetting)"


def check_angle(name: str, value) -> float:
    """`value` as a float if it is a contact angle in [0, 90) degrees, else ValueError naming
    `name`, the value and the allowed range (NaN, infinities, bools and strings refused)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name}: {value!r}, allowed {ALLOWED}")
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v < 90.0):
        raise ValueError(f"{name}: {value!r}, allowed {ALLOWED}")
    return v


def cos_deg(theta_deg: float) -> float:
    """cos(theta) for theta in degrees; exactly 1.0 at 0 (the zero-angle numbers unchanged)."""
    return 1.0 if theta_deg == 0 else math.cos(math.radians(theta_deg))
