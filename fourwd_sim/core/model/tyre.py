"""
Burckhardt combined-slip tyre model (report Eq. 2.17-2.25), in vector form.

With the wheel-centre velocity ``v_w`` and the rotational equivalent velocity
``v_R = omega r_stat`` (Eq. 2.11) both in the wheel frame, the contact patch
slides over the road with ``v_s = v_w - v_R``. Eq. 2.21 is then

    s_res = |v_s| / max(|v_w|, v_R . v_w / |v_w|)

(the denominator is ``|v_w| max(1, lambda cos alpha)``), and Eq. 2.24-2.25 are

    (F_x, F_y) = -F_z mu(s_res) v_s / |v_s|,

i.e. the friction force opposes the sliding velocity with magnitude mu Fz.
This is the printed model exactly for forward motion, and it needs no
``atan``, no case split on driving/braking (Table 1) and works unchanged in
reverse (where the printed alpha would be near pi).
"""
from __future__ import annotations

import math

from .jit import njit


@njit(inline='always')
def mu_bounded(s: float, c1: float, c2: float, c3: float) -> float:
    """
    Bounded Burckhardt friction mu_b(s) for a resultant slip s >= 0.

    Eq. 2.23 is mu(s) = c1 (1 - exp(-c2 s)) - c3 s. Deviation: printed as is,
    it turns negative at large slip (dry asphalt: s > 2.46), where a tyre
    would push *along* its sliding velocity and create energy. s_res = 1 is a
    locked wheel, i.e. full sliding; beyond it the contact patch cannot slide
    "more", so mu is held at its full-sliding value mu(1) (and never below 0):
    mu_b(s) = max(mu(min(s, 1)), 0). All seven Table 2 surfaces have mu(1) > 0.
    """
    if s <= 1.0:
        mu = -c1 * math.expm1(-c2 * s) - c3 * s
    else:
        mu = -c1 * math.expm1(-c2) - c3
    return mu if mu > 0.0 else 0.0


@njit(inline='always')
def mu_over_slip(s: float, c1: float, c2: float, c3: float) -> float:
    """mu_b(s) / s, finite at s = 0 (its limit there is chapter 3's c = c1 c2 - c3)."""
    if s < 1e-9:
        return c1 * c2 * (1.0 - 0.5 * c2 * s) - c3
    return mu_bounded(s, c1, c2, c3) / s


@njit(inline='always')
def wheel_force(vxw: float, vyw: float, omega: float, r_stat: float, fz: float,
                c1: float, c2: float, c3: float, v_reg: float) -> tuple:
    """
    Compute the tyre force of one wheel in its own frame.

    Parameters
    ----------
    vxw : float
        Wheel-centre velocity along the wheel plane, m/s.
    vyw : float
        Wheel-centre velocity across the wheel plane (left), m/s.
    omega : float
        Wheel angular speed, rad/s.
    r_stat : float
        Static radius, m (Eq. 2.12).
    fz : float
        Wheel load, N.
    c1 : float
        Burckhardt coefficient c1.
    c2 : float
        Burckhardt coefficient c2.
    c3 : float
        Burckhardt coefficient c3.
    v_reg : float
        Regularisation speed, m/s.

    Returns
    -------
    tuple
        (fx_n, fy_n, slip, mu): longitudinal and lateral force in the wheel
        frame (N), resultant slip s_res and the friction coefficient used.

    """
    v_r = omega * r_stat                      # Eq. 2.11
    sx = vxw - v_r                            # sliding velocity of the patch
    sy = vyw
    vw2 = vxw * vxw + vyw * vyw
    # Deviation (standstill): Eq. 2.17-2.21 divide by |v_w|. Below v_reg the
    # divisor is replaced by the C1 blend v_reg/2 + |v_w|^2/(2 v_reg) >= v_reg/2,
    # so that near rest the force becomes a smooth, bounded viscous law
    # F = -Fz c v_s / den instead of a 0/0. At |v_w| >= v_reg nothing changes.
    if vw2 >= v_reg * v_reg:
        vw_r = math.sqrt(vw2)
    else:
        vw_r = 0.5 * (v_reg + vw2 / v_reg)
    # den = |v_w| max(1, lambda cos alpha) = max(|v_w|, v_R cos(alpha))
    # (Table 1, cos(alpha) = v_xw / |v_w|), kept as q = den |v_w|: one
    # division fewer on the critical path.
    q = vw_r * vw_r
    proj = v_r * vxw
    if proj > q:
        q = proj
    sn = math.sqrt(sx * sx + sy * sy)
    s = sn * vw_r / q                         # Eq. 2.21
    if s < 1e-9:
        k = fz * mu_over_slip(s, c1, c2, c3) * vw_r / q     # limit: Fz c / den
        mu = k * sn / fz
    else:
        mu = mu_bounded(s, c1, c2, c3)        # Eq. 2.23, bounded
        k = fz * mu / sn                      # Fz mu(s) / |v_s|
    return -k * sx, -k * sy, s, mu            # Eq. 2.24, 2.25
