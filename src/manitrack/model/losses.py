"""Typical joint friction and damping, which the realistic plant adds where the URDF gives none.

Coulomb friction F_i [N m] and viscous damping D_i [N m s/rad] per joint, where the URDF's
``<dynamics friction>`` / ``damping`` is zero or absent (a URDF value is always kept): on the
Panda's joints F = phi_1 of Gaz et al. 2019 (IEEE RA-L 4(4)), D from the URDF; on every other
joint F_i = D_i [per rad/s] = 1 % of the effort limit (none where it is unlimited), an
order-of-magnitude choice of ours. Sources and figures: docs/robots.md.
"""

from __future__ import annotations

import numpy as np

#: [N m] phi_1 of Gaz et al. 2019, by joint name
GAZ_2019_PANDA_FRICTION = {"panda_joint1": 0.54615, "panda_joint2": 0.87224,
                           "panda_joint3": 0.64068, "panda_joint4": 1.2794,
                           "panda_joint5": 0.83904, "panda_joint6": 0.30301,
                           "panda_joint7": 0.56489}
TYPICAL_FRACTION = 0.01  # of the effort limit: F [N m], and D [N m s/rad] per rad/s


def typical_losses(joint_names, effort_limit, damping, friction):
    """(damping, friction, note): the URDF's values, with the typical ones where they are 0."""
    typical = np.where(np.isfinite(effort_limit), TYPICAL_FRACTION * effort_limit, 0.0)
    gaz = np.array([GAZ_2019_PANDA_FRICTION.get(j, np.nan) for j in joint_names])
    new_d = np.where(damping > 0, damping, typical)
    new_f = np.where(friction > 0, friction, np.where(np.isnan(gaz), typical, gaz))
    added = [j for j, d0, f0 in zip(joint_names, damping, friction, strict=True)
             if d0 <= 0 or f0 <= 0]
    source = "Gaz et al. 2019 (Panda)" if np.any(np.isfinite(gaz)) else "1 % of the effort limit"
    note = (f"typical joint friction / damping added where the URDF gives none ({source}; "
            f"docs/robots.md) on {added}" if added else None)
    return new_d, new_f, note
