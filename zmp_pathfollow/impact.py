"""Flat-foot rigid impact of the swing sole and the leg swap (docs/method.md, "Impact and leg swap").

On the floating model (q_f from the pre-impact stance, nothing holds the old stance foot during the
impact), the landing sole's three velocities (x, z, pitch) jump to zero:

    M_f (q̇_f⁺ - q̇_f⁻) = J_2ᵀ Λ,        J_2 q̇_f⁺ = 0,

with J_2 the landing sole Jacobian (world axes, at the sole origin) and Λ = (F_x, F_z, M_y) the impulse
of the ground on the robot [N·s, N·s, N·m·s]. Solved by Pinocchio's `impulseDynamics`. Admissible iff
Λ_z > 0, |Λ_x| <= μ Λ_z, the impulse's centre of pressure -M_y/F_z lies on the landing sole and the old
stance foot's heel and toe move up afterwards. Then the roles swap, s <- 0 and
ṡ⁺ = q_d'(0)ᵀ q̇⁺ / |q_d'(0)|² (eq. 32).

`native_impact` is `impact` in one call of the C++ extension (`native.flat_impact`): the same
statements on the extension's copies of the models, every field equal to round-off, in 6 instead of
about 60 us; `native_toe_impact` does the same for `toe_impact`, the stance foot on its toe edge
(`native.toe_impact`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import native
from .description import other_side
from .gait import Gait
from .model import Biped

#: Default Coulomb friction coefficient between sole and floor (dimensionless).
DEFAULT_MU = 0.7


@dataclass(frozen=True)
class ImpactResult:
    """One flat-foot impact and the state it hands to the next step.

    Pre-impact: `side` (stance leg before the impact), `q_f` (9, world), `v_f_before` (9),
    `landing_pose` / `landing_velocity` (x, z, pitch of the landing sole and its rates).
    Impulse `impulse` = Λ = (F_x, F_z, M_y) on the robot at the landing sole origin [N·s, N·s, N·m·s];
    `v_f_after` (9). Next step: `new_side`, `q` and `dq` in the new role order, `stance_x` [m] (landing
    sole x), `sdot` ṡ⁺ of eq. 32 (None when no gait was given).
    Admissibility values: `normal_impulse` Λ_z, `friction_ratio` |Λ_x|/Λ_z (inf if Λ_z <= 0), `mu`,
    `impulse_cop` -M_y/F_z [m] along the sole, `sole_extent` (heel_x, toe_x), `lift_velocity`
    (ż heel, ż toe) of the old stance foot after the impact [m/s].
    Energy: `kinetic_energy_before`, `kinetic_energy_after` [J].
    """

    side: str
    new_side: str
    q_f: np.ndarray
    v_f_before: np.ndarray
    v_f_after: np.ndarray
    landing_pose: np.ndarray
    landing_velocity: np.ndarray
    impulse: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    stance_x: float
    sdot: float | None
    mu: float
    normal_impulse: float
    friction_ratio: float
    impulse_cop: float
    sole_extent: tuple[float, float]
    lift_velocity: np.ndarray
    kinetic_energy_before: float
    kinetic_energy_after: float

    @property
    def normal_ok(self) -> bool:
        """Λ_z > 0: the floor pushes, it does not pull."""
        return self.normal_impulse > 0.0

    @property
    def friction_ok(self) -> bool:
        """|Λ_x| <= μ Λ_z: the landing foot does not slide."""
        return self.normal_ok and self.friction_ratio <= self.mu

    @property
    def cop_ok(self) -> bool:
        """The impulse's centre of pressure lies on the landing sole: the foot does not tip."""
        return self.normal_ok and self.sole_extent[0] <= self.impulse_cop <= self.sole_extent[1]

    @property
    def lift_ok(self) -> bool:
        """The old stance heel and toe move up after the impact (ż > 0): the foot leaves the floor."""
        return bool(np.all(self.lift_velocity > 0.0))

    @property
    def admissible(self) -> bool:
        """All four admissibility conditions hold (docs/method.md, "Impact and leg swap")."""
        return self.normal_ok and self.friction_ok and self.cop_ok and self.lift_ok

    def violations(self) -> tuple[str, ...]:
        """One line per violated condition, with its value (empty when admissible)."""
        out = []
        if not self.normal_ok:
            out.append(f"normal impulse {self.normal_impulse:.4g} N·s <= 0")
        elif not self.friction_ok:
            out.append(f"impulse friction ratio {self.friction_ratio:.4g} > mu = {self.mu}")
        if self.normal_ok and not self.cop_ok:
            out.append(f"impulse centre of pressure {self.impulse_cop:.4g} m off the sole "
                       f"[{self.sole_extent[0]}, {self.sole_extent[1]}] m")
        if not self.lift_ok:
            out.append(f"old stance foot does not lift: heel ż = {self.lift_velocity[0]:.4g}, "
                       f"toe ż = {self.lift_velocity[1]:.4g} m/s")
        return tuple(out)


def impact(biped: Biped, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float = 0.0,
           mu: float = DEFAULT_MU, gait: Gait | None = None) -> ImpactResult:
    """The swing sole of stance `side` lands flat at (q, q̇) (role order): impulse, jump, leg swap.

    `gait` supplies q_d'(0) for ṡ⁺ (eq. 32); without it `sdot` is None.
    """
    q = np.asarray(q, dtype=float)
    q_f = biped.configuration(side, q, stance_x)
    soles = biped.soles(q_f)
    v_before = biped.velocity_map(side, q_f, soles[side][1]) @ np.asarray(dq, dtype=float)
    return floating_impact(biped, side, q_f, v_before, mu, gait, soles)


def native_impact(biped: Biped, side: str, q: np.ndarray, dq: np.ndarray, stance_x: float = 0.0,
                  mu: float = DEFAULT_MU, gait: Gait | None = None) -> ImpactResult:
    """`impact` in one call of the C++ extension (`native.flat_impact`): the same statements on the
    extension's copies of the biped's models, every field equal to `impact`'s to round-off
    (tests/test_impact_native.py). Needs the extension (`native.require`).
    """
    return _native_result(biped, side, mu, native.flat_impact(biped, side, q, dq, stance_x, gait))


def _native_result(biped: Biped, side: str, mu: float, solved: tuple) -> ImpactResult:
    """The `ImpactResult` of the extension's tuple (`native.flat_impact`, `native.toe_impact`)."""
    (q_f, v_before, v_after, landing_pose, landing_velocity, lam, new_q, new_dq, new_x, f_z, friction_ratio, cop,
     lift, ke_before, ke_after, sdot) = solved
    desc = biped.description
    return ImpactResult(
        side=side, new_side=other_side(side), q_f=q_f, v_f_before=v_before, v_f_after=v_after,
        landing_pose=landing_pose, landing_velocity=landing_velocity, impulse=lam, q=new_q, dq=new_dq,
        stance_x=new_x, sdot=sdot, mu=float(mu), normal_impulse=f_z, friction_ratio=friction_ratio,
        impulse_cop=cop, sole_extent=(desc.heel_x, desc.toe_x), lift_velocity=lift,
        kinetic_energy_before=ke_before, kinetic_energy_after=ke_after)


def toe_impact(biped: Biped, side: str, theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray,
               stance_x: float = 0.0, mu: float = DEFAULT_MU, gait: Gait | None = None) -> ImpactResult:
    """The swing sole lands flat while the `side` foot stands on its toe edge, pitched θ [rad] (heel up)
    and turning at θ̇ [rad/s] (the rotation phase, `model.ToeModel`): the same impact on the floating
    model at q_f = `Biped.toe_configuration`, q̇_f⁻ = T₇ (θ̇, q̇) (`Biped.toe_velocity_map`); the old
    stance foot, released, must leave the floor with its toe and heel."""
    q_f = biped.toe_configuration(side, theta, np.asarray(q, dtype=float), stance_x)
    v_before = biped.toe_velocity_map(side, q_f, stance_x) @ np.r_[dtheta, np.asarray(dq, dtype=float)]
    return floating_impact(biped, side, q_f, v_before, mu, gait)


def native_toe_impact(biped: Biped, side: str, theta: float, q: np.ndarray, dtheta: float, dq: np.ndarray,
                      stance_x: float = 0.0, mu: float = DEFAULT_MU, gait: Gait | None = None) -> ImpactResult:
    """`toe_impact` in one call of the C++ extension (`native.toe_impact`): `native_impact`'s statements
    after the toe's configuration and velocity map, every field equal to `toe_impact`'s to round-off
    (tests/test_impact_native.py). Needs the extension (`native.require`).
    """
    return _native_result(biped, side, mu, native.toe_impact(biped, side, theta, q, dtheta, dq, stance_x, gait))


def floating_impact(biped: Biped, side: str, q_f: np.ndarray, v_before: np.ndarray, mu: float = DEFAULT_MU,
                    gait: Gait | None = None, soles: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
                    ) -> ImpactResult:
    """The impact of the swing sole of stance `side` at the floating state (q_f, q̇_f⁻) (module docstring):
    Pinocchio's `impulseDynamics` on the landing sole's three constraints, the admissibility values, and
    the leg swap. `soles`: `Biped.soles` at q_f, if known."""
    model, data = biped.model, biped.data
    landing = other_side(side)
    soles = biped.soles(q_f) if soles is None else soles
    (landing_pose, J2), (old_pose, J1) = soles[landing], soles[side]
    landing_velocity = J2 @ v_before
    Mf = pin.crba(model, data, q_f).copy()
    v_after = pin.impulseDynamics(model, data, q_f, v_before, J2, 0.0, 0.0).copy()
    Lam = np.array(data.impulse_c, dtype=float).copy()
    ke_before = 0.5 * float(v_before @ Mf @ v_before)
    ke_after = 0.5 * float(v_after @ Mf @ v_after)

    # Old stance foot after the impact: it is released, so its heel and toe must move up.
    feet = biped.foot_points(old_pose, J1 @ v_after)
    lift = np.array([feet.heel_velocity[1], feet.toe_velocity[1]])

    f_x, f_z, m_y = Lam
    normal_ok = f_z > 0.0
    friction_ratio = abs(f_x) / f_z if normal_ok else float("inf")
    cop = -m_y / f_z if f_z != 0.0 else float("nan")

    idx_new = biped.joint_indices(landing)
    new_q = q_f[idx_new].copy()
    new_dq = v_after[idx_new].copy()
    sdot = gait.path_sdot(new_dq) if gait is not None else None
    desc = biped.description
    return ImpactResult(
        side=side, new_side=landing, q_f=q_f, v_f_before=v_before, v_f_after=v_after,
        landing_pose=landing_pose, landing_velocity=landing_velocity, impulse=Lam, q=new_q, dq=new_dq,
        stance_x=float(landing_pose[0]), sdot=sdot, mu=float(mu), normal_impulse=float(f_z),
        friction_ratio=float(friction_ratio), impulse_cop=float(cop),
        sole_extent=(desc.heel_x, desc.toe_x), lift_velocity=lift,
        kinetic_energy_before=ke_before, kinetic_energy_after=ke_after)
