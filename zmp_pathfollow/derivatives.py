"""Exact first derivatives of what the gait designer builds from a joint path (docs/design.md).

Three pieces, each a value with its Jacobian, in role order (stance hip, knee, ankle, swing hip,
knee, ankle) and on the model re-rooted at the stance sole (`model.StanceModel`), whose root sits at
rest at the origin:

* `PlanarChain`: the sagittal kinematic chain from the stance sole to the swing sole, read from the
  re-rooted model's joint placements (hip, knee and ankle offsets of any kind, not only in-line legs).
  Pose (x, z, pitch) = P₀ R(y₀) P₁ R(y₁) ... R(y₅) P_sole with (p, θ)(p', θ') = (p + R(θ) p', θ + θ'),
  R(θ)(x, z) = (c x + s z, -s x + c z). A rotation about the joint origin o_j moves a downstream point
  p by ∂p/∂y_j = ((p - o_j)_z, -(p - o_j)_x) and the pitch by 1, so ∂²p/∂y_j∂y_k = -(p - o_max(j,k)).
* `path_terms`: the zero dynamics and the w-affine torques and ground wrench on the path
  (docs/method.md, "Zero dynamics and the return map") with their partial derivatives in q, q', q''
  and the ZMP l. With f(y, v, a) the re-rooted floating model's RNEA (ground wrench rows, then joint
  torques), g = f(y, 0, 0), m₁ = M_f y', n = f(y, y', y'') - g and the ZMP row r = (0, l, 1):

      a·q_d' = r·m₁,  α = -r·n / r·m₁,  β = -r·g / r·m₁,  f = (α m₁ + n) w + (β m₁ + g).

  ∂m₁/∂y is RNEA's ∂/∂q at (y, 0, y') less the gravity's; ∂n/∂y, ∂n/∂y' are RNEA's at (y, y', y'')
  less the gravity's; ∂m₁/∂y' = ∂n/∂y'' = M_f (`pinocchio.computeRNEADerivatives`,
  `computeGeneralizedGravityDerivatives`).
* `impact_terms`: the flat-foot impact map at the posture q (old roles) and its derivative in q. In
  the re-rooted floating model the old stance sole is the root, so T = [0; S] and the KKT system
  K [V; Λ] = [M_f T; 0], K = [[M_f, -J₂ᵀ], [J₂, 0]] gives the velocity after impact V (its root rows
  are the old stance sole's rate) and the impulse Λ on the landing sole; differentiating,
  K ∂[V; Λ] = [∂M_f (T - V) + ∂J₂ᵀ Λ; -∂J₂ V], with ∂(M_f u) from RNEA's derivatives at (y, 0, u)
  and ∂J₂ from the planar chain.

Native coordinates y = S q (`StanceModel.to_native`) are used inside; every result is in role order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .description import N_JOINTS
from .errors import ModelError
from .model import Biped, StanceModel, planar_pose, swap_roles

#: Number of joints of the re-rooted model's chain: stance ankle, knee, hip (reversed), swing hip, knee, ankle.
CHAIN_JOINTS = N_JOINTS
#: Index in the chain of the reversed stance hip, whose frame carries the torso.
TORSO_JOINT = 2
#: Index in the chain of the swing hip.
SWING_HIP_JOINT = 3


def native_matrix() -> np.ndarray:
    """S (6x6) with y = S q (role order to the re-rooted model's coordinates; S = Sᵀ = S⁻¹)."""
    S = np.zeros((N_JOINTS, N_JOINTS))
    S[StanceModel.ORDER, np.arange(N_JOINTS)] = StanceModel.SIGN
    return S


_S = native_matrix()
#: swap_roles as a matrix: swap(x) = P x.
SWAP = swap_roles(np.eye(N_JOINTS))


def _perp(v: np.ndarray) -> np.ndarray:
    """(v_z, -v_x): the rate of a point at v from a rotation origin, per unit rotation about +y."""
    return np.stack([v[..., 1], -v[..., 0]], axis=-1)


@dataclass(frozen=True)
class ChainPoses:
    """The chain at N postures: swing sole pose (x, z, pitch) relative to the stance sole, its
    Jacobian in role coordinates (N, 3, 6), the joint origins (N, 6, 2), the torso pitch (N) and,
    when asked for, ∂J/∂q (N, 3, 6, 6)."""

    pose: np.ndarray
    jacobian: np.ndarray
    origins: np.ndarray
    torso_pitch: np.ndarray
    hessian: np.ndarray | None = None


@dataclass(frozen=True)
class PlanarChain:
    """Sagittal chain stance sole → swing sole of one stance side (module docstring).

    `placements` are the (x, z, pitch) of the six joints' placements in the re-rooted model, then the
    swing sole frame's; the lateral (y) offsets do not enter the sagittal plane. Coordinates are the
    model's native y; `pose` and its Jacobian take role-ordered q.
    """

    placements: tuple[tuple[float, float, float], ...]

    @classmethod
    def of(cls, biped: Biped, side: str) -> "PlanarChain":
        """The chain of `biped` standing on `side`, from its re-rooted model (`Biped.stance_model`)."""
        stance = biped.stance_model(side)
        model = stance.model
        frame = model.frames[stance.swing_sole_id]
        placements = [model.jointPlacements[j] for j in range(2, 2 + CHAIN_JOINTS)] + [frame.placement]
        out = []
        for pl in placements:
            pose = planar_pose(pl)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            if not np.allclose(pl.rotation, [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], rtol=0.0, atol=1e-12):
                raise ModelError("a joint or sole placement is rotated off the sagittal plane; the designer's "
                                 "planar kinematics need rotations about y only", path=str(biped.urdf_path))
            out.append((float(pose[0]), float(pose[1]), float(pose[2])))
        if frame.parentJoint != 1 + CHAIN_JOINTS:
            raise ModelError(f"sole frame '{frame.name}' is not on the swing ankle", path=str(biped.urdf_path))
        return cls(placements=tuple(out))

    @property
    def native(self) -> np.ndarray:
        """S (6x6): native coordinates y = S q of role-ordered q (`native_matrix`)."""
        return _S

    @staticmethod
    def from_native_stance(y: np.ndarray) -> np.ndarray:
        """Role-ordered stance hip, knee, ankle from the chain's first three coordinates (the reversed
        stance ankle, knee, hip)."""
        return StanceModel.from_native(np.concatenate([y, np.zeros(3)]))[:3]

    @property
    def torso_offset(self) -> float:
        """The placements' pitch below the torso [rad]: torso pitch = torso_row · q + torso_offset."""
        return sum(self.pitch(k) for k in range(TORSO_JOINT + 1))

    def torso_row(self) -> np.ndarray:
        """∂(torso pitch)/∂q (6): the torso's pitch is the sum of the chain's first three coordinates."""
        return _S[:TORSO_JOINT + 1].sum(axis=0)

    def vector(self, k: int) -> np.ndarray:
        """Translation (x, z) of placement k [m]."""
        return np.array(self.placements[k][:2])

    def pitch(self, k: int) -> float:
        """Pitch of placement k [rad] (0 for the URDF's unrotated joint frames)."""
        return self.placements[k][2]

    def poses(self, q: np.ndarray, hessian: bool = False) -> ChainPoses:
        """Swing sole pose, Jacobian (and ∂J/∂q with `hessian`) at role-ordered postures q (N x 6)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        y = StanceModel.to_native(q)
        n = q.shape[0]
        p = np.zeros((n, 2))
        th = np.zeros(n)
        origins = np.empty((n, CHAIN_JOINTS, 2))
        torso = np.empty(n)
        for k, (px, pz, pitch) in enumerate(self.placements):
            c, s = np.cos(th), np.sin(th)
            p = p + np.column_stack([c * px + s * pz, -s * px + c * pz])
            th = th + pitch
            if k == CHAIN_JOINTS:
                break
            origins[:, k] = p
            th = th + y[:, k]
            if k == TORSO_JOINT:
                torso = th.copy()
        rel = p[:, None, :] - origins  # (n, 6, 2)
        Jy = np.empty((n, 3, CHAIN_JOINTS))
        Jy[:, :2, :] = np.moveaxis(_perp(rel), 1, 2)
        Jy[:, 2, :] = 1.0
        J = Jy @ _S
        H = None
        if hessian:
            # ∂²p/∂y_j∂y_k = -(p - o_max(j,k)); the pitch is linear in y
            idx = np.maximum.outer(np.arange(CHAIN_JOINTS), np.arange(CHAIN_JOINTS))
            Hy = np.zeros((n, 3, CHAIN_JOINTS, CHAIN_JOINTS))
            Hy[:, :2] = -np.moveaxis(rel[:, idx, :], 3, 1)
            H = np.einsum("nrjk,ja,kb->nrab", Hy, _S, _S)
        return ChainPoses(pose=np.column_stack([p, th]), jacobian=J, origins=origins, torso_pitch=torso,
                          hessian=H)

    def floating_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """J₂ (3x9) of the swing sole in the re-rooted floating model at q (root x, z, pitch, then the
        native joints) and ∂J₂/∂q (3x9x6, role coordinates); the root's pitch is a rotation about the
        stance sole origin, upstream of every joint."""
        c = self.poses(q, hessian=True)
        p = c.pose[0, :2]
        J = np.zeros((3, 9))
        J[0, 0] = J[1, 1] = 1.0
        J[:2, 2] = _perp(p)
        J[2, 2] = 1.0
        J[:, 3:] = c.jacobian[0] @ _S  # back to native columns (S is an involution)
        dJ = np.zeros((3, 9, N_JOINTS))
        # ∂(root pitch column)/∂q = (∂p_z, -∂p_x)/∂q
        dJ[:2, 2, :] = _perp(c.jacobian[0][:2].T).T
        dJ[:, 3:, :] = np.einsum("rab,ja->rjb", c.hessian[0], _S)
        return J, dJ

    def toe_floating_jacobian(self, q: np.ndarray, theta: float, toe_x: float) -> tuple[np.ndarray, np.ndarray]:
        """J₂ (3x9) of the swing sole in the toe model (`model.ToeModel`: root x, z, pitch at the stance
        toe edge, then the native joints) with the stance foot pitched θ about its toe at x = toe_x of
        its sole, and ∂J₂/∂(θ, q) (3x9x7, q in role coordinates).

        World from stance sole: p ↦ t + R(θ)(p - t), t = (toe_x, 0). The root pitch turns the sole
        about the toe, ∂p/∂θ = ⊥(R(θ)(p - t)); a joint's column is R(θ) times its column in the
        stance sole's frame, and ∂(R(θ) v)/∂θ = ⊥(R(θ) v) with ⊥(a, b) = (b, -a)."""
        c = self.poses(q, hessian=True)
        Jr, H = c.jacobian[0], c.hessian[0]
        co, si = math.cos(theta), math.sin(theta)
        R = np.array([[co, si], [-si, co]])
        r = R @ (c.pose[0, :2] - np.array([toe_x, 0.0]))
        J = np.zeros((3, 9))
        J[0, 0] = J[1, 1] = 1.0
        J[:2, 2] = _perp(r)
        J[2, 2] = 1.0
        RJ = R @ Jr[:2]  # role columns
        J[:2, 3:] = RJ @ _S
        J[2, 3:] = Jr[2] @ _S
        dJ = np.zeros((3, 9, N_JOINTS + 1))
        dJ[:2, 2, 0] = _perp(_perp(r))
        dJ[:2, 3:, 0] = _perp(RJ.T).T @ _S
        dJ[:2, 2, 1:] = _perp(RJ.T).T
        dJ[:2, 3:, 1:] = np.einsum("ij,jab,ac->icb", R, H[:2], _S)
        return J, dJ


# -- the path dynamics with derivatives ------------------------------------------------------------
@dataclass(frozen=True)
class PathTerms:
    """The zero dynamics at N samples and their partial derivatives (module docstring).

    Values: `denominator` a·q_d', `alpha`, `beta` (N); `f_w`, `f_0` (N, 9): ground wrench (F_x, F_z, M_y)
    then the joint torques in role order, per unit w and constant (τ = f_w[3:] w + f_0[3:]).
    Partials, for each value V: `d_q[V]`, `d_dq[V]`, `d_ddq[V]` (shape of V + (6,)), `d_l[V]` (shape of V).
    """

    denominator: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    f_w: np.ndarray
    f_0: np.ndarray
    d_q: dict
    d_dq: dict
    d_ddq: dict
    d_l: dict


def _role_rows(f9: np.ndarray) -> np.ndarray:
    """(…, 9) native RNEA rows → ground wrench then role-ordered torques (S is an involution)."""
    out = np.array(f9, copy=True)
    out[..., 3:] = StanceModel.from_native(f9[..., 3:])
    return out


def _role_matrix(d9: np.ndarray, columns: np.ndarray = _S) -> np.ndarray:
    """(…, 9, k) native rows, native columns → wrench and role-ordered rows, the path's columns
    (`columns`: S for the six joints)."""
    rows = np.array(d9, copy=True)
    rows[..., 3:, :] = np.einsum("ij,...jk->...ik", _S, d9[..., 3:, :])
    return rows @ columns


@dataclass(frozen=True)
class PathPrimitives:
    """RNEA's pieces of the path dynamics at N samples (native coordinates, module docstring):
    g, m₁ = M_f y', n = f(y, y', y'') - g (N, 9), the joint columns of M_f (N, 9, 6) and the partials
    ∂g/∂y, ∂m₁/∂y, ∂n/∂y, ∂n/∂y' (N, 9, 6). They do not depend on the ZMP path."""

    g: np.ndarray
    m1: np.ndarray
    n: np.ndarray
    M: np.ndarray
    dg: np.ndarray
    dm1: np.ndarray
    dn: np.ndarray
    dnv: np.ndarray


def path_primitives(biped: Biped, side: str, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> PathPrimitives:
    """`PathPrimitives` at N samples of a path (q, q', q'' in role order, N x 6): per sample one
    gravity, one gravity derivative and two RNEA derivatives of the re-rooted floating model."""
    stance = biped.stance_model(side)
    model, data = stance.model, stance.data
    n = len(q)
    y, dy, ddy = (StanceModel.to_native(np.asarray(a, dtype=float)) for a in (q, dq, ddq))
    zero = np.zeros(model.nv)
    out = PathPrimitives(g=np.empty((n, 9)), m1=np.empty((n, 9)), n=np.empty((n, 9)), M=np.empty((n, 9, 6)),
                         dg=np.empty((n, 9, 6)), dm1=np.empty((n, 9, 6)), dn=np.empty((n, 9, 6)),
                         dnv=np.empty((n, 9, 6)))
    y9, v9, a9 = np.zeros(9), np.zeros(9), np.zeros(9)
    for i in range(n):
        y9[3:], v9[3:], a9[3:] = y[i], dy[i], ddy[i]
        g = pin.computeGeneralizedGravity(model, data, y9)
        out.g[i] = g
        dg = pin.computeGeneralizedGravityDerivatives(model, data, y9)[:, 3:]
        out.dg[i] = dg
        d_q, _, M = pin.computeRNEADerivatives(model, data, y9, zero, v9)
        out.M[i] = M[:, 3:]
        out.m1[i] = M[:, 3:] @ dy[i]
        out.dm1[i] = d_q[:, 3:] - dg
        d_q, d_v, _ = pin.computeRNEADerivatives(model, data, y9, v9, a9)
        out.n[i] = data.tau - g
        out.dn[i] = d_q[:, 3:] - dg
        out.dnv[i] = d_v[:, 3:]
    return out


def path_terms(biped: Biped, side: str, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, zmp: np.ndarray,
               primitives: PathPrimitives | None = None) -> PathTerms:
    """α, β, a·q_d' and the w-affine ground wrench and torques at N samples of a path (q, q', q''
    in role order, N x 6; l the ZMP, N), with their partial derivatives (module docstring).
    `primitives` (`path_primitives` of the same samples) serve several ZMP paths of one joint path."""
    p = primitives if primitives is not None else path_primitives(biped, side, q, dq, ddq)
    return _row_terms(p, zmp, _S)


def _row_terms(p: PathPrimitives, zmp: np.ndarray, columns: np.ndarray) -> PathTerms:
    """`PathTerms` of the row r = (0, l, 1) of the root rows on primitives `p`, whose partials' native
    columns map to the path's own by `columns` (S for the flat phase, `TOE_COLUMNS` for rotation)."""
    g, m1, nn, Mf, dg, dm1, dn, dnv = p.g, p.m1, p.n, p.M, p.dg, p.dm1, p.dn, p.dnv
    n = len(g)
    k = Mf.shape[-1]
    zmp = np.broadcast_to(np.asarray(zmp, dtype=float), (n,))
    r = np.zeros((n, 9))
    r[:, 1] = zmp
    r[:, 2] = 1.0

    def row(a: np.ndarray) -> np.ndarray:
        return np.einsum("ni,ni...->n...", r, a)

    den = row(m1)
    alpha = -row(nn) / den
    beta = -row(g) / den
    # partials in native columns: (∂/∂y, ∂/∂y', ∂/∂y'') of den, α, β
    d_den = (row(dm1), row(Mf), np.zeros((n, k)))
    d_alpha = tuple(-(row(dnx) + alpha[:, None] * dd) / den[:, None]
                    for dnx, dd in zip((dn, dnv, Mf), d_den, strict=True))
    d_beta = (-(row(dg) + beta[:, None] * d_den[0]) / den[:, None],
              -(beta[:, None] * d_den[1]) / den[:, None], np.zeros((n, k)))
    l_den = m1[:, 1]
    l_alpha = -(nn[:, 1] + alpha * l_den) / den
    l_beta = -(g[:, 1] + beta * l_den) / den
    f_w = alpha[:, None] * m1 + nn
    f_0 = beta[:, None] * m1 + g
    zeros = np.zeros((n, 9, k))
    d_fw = tuple(m1[:, :, None] * da[:, None, :] + alpha[:, None, None] * dm + dnx
                 for da, dm, dnx in zip(d_alpha, (dm1, Mf, zeros), (dn, dnv, Mf), strict=True))
    d_f0 = tuple(m1[:, :, None] * db[:, None, :] + beta[:, None, None] * dm + dgx
                 for db, dm, dgx in zip(d_beta, (dm1, Mf, zeros), (dg, zeros, zeros), strict=True))
    l_fw = m1 * l_alpha[:, None]
    l_f0 = m1 * l_beta[:, None]
    partials = []
    for j in range(3):
        partials.append({"denominator": d_den[j] @ columns, "alpha": d_alpha[j] @ columns,
                         "beta": d_beta[j] @ columns, "f_w": _role_matrix(d_fw[j], columns),
                         "f_0": _role_matrix(d_f0[j], columns)})
    return PathTerms(denominator=den, alpha=alpha, beta=beta, f_w=_role_rows(f_w), f_0=_role_rows(f_0),
                     d_q=partials[0], d_dq=partials[1], d_ddq=partials[2],
                     d_l={"denominator": l_den, "alpha": l_alpha, "beta": l_beta, "f_w": _role_rows(l_fw),
                          "f_0": _role_rows(l_f0)})


# -- the rotation phase's path dynamics with derivatives -------------------------------------------
def toe_native(Q: np.ndarray) -> np.ndarray:
    """(θ_f, q) (N x 7, q in role order) in the toe model's coordinates (θ_f, y = S q)."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    out = np.empty_like(Q)
    out[:, 0] = Q[:, 0]
    out[:, 1:] = StanceModel.to_native(Q[:, 1:])
    return out


#: The rotation phase's columns (θ_f, then the joints): native (θ_f, y) to (θ_f, q in role order).
TOE_COLUMNS = np.zeros((N_JOINTS + 1, N_JOINTS + 1))
TOE_COLUMNS[0, 0] = 1.0
TOE_COLUMNS[1:, 1:] = _S


def toe_path_primitives(biped: Biped, side: str, Q: np.ndarray, dQ: np.ndarray, ddQ: np.ndarray) -> PathPrimitives:
    """`PathPrimitives` of the rotation phase at N samples of its 7-D path Q = (θ_f, q) (q in role order,
    N x 7) on `model.ToeModel` (the tree rooted at the toe edge, its translation at rest, its pitch
    θ_f): the root rows are the toe reaction (R_x, R_z) and the moment about the toe (the pivot row),
    the columns are (θ_f, y)."""
    toe = biped.toe_model(side)
    model, data = toe.model, toe.data
    n = len(Q)
    Y, dY, ddY = (toe_native(a) for a in (Q, dQ, ddQ))
    zero = np.zeros(model.nv)
    k = N_JOINTS + 1
    out = PathPrimitives(g=np.empty((n, 9)), m1=np.empty((n, 9)), n=np.empty((n, 9)), M=np.empty((n, 9, k)),
                         dg=np.empty((n, 9, k)), dm1=np.empty((n, 9, k)), dn=np.empty((n, 9, k)),
                         dnv=np.empty((n, 9, k)))
    y9, v9, a9 = np.zeros(9), np.zeros(9), np.zeros(9)
    for i in range(n):
        y9[2:], v9[2:], a9[2:] = Y[i], dY[i], ddY[i]
        g = pin.computeGeneralizedGravity(model, data, y9).copy()
        out.g[i] = g
        dg = _pitch_fixed(pin.computeGeneralizedGravityDerivatives(model, data, y9), g)
        out.dg[i] = dg
        d_q, _, M = pin.computeRNEADerivatives(model, data, y9, zero, v9)
        M = np.triu(M) + np.triu(M, 1).T
        out.M[i] = M[:, 2:]
        out.m1[i] = M[:, 2:] @ dY[i]
        out.dm1[i] = _pitch_fixed(d_q, M @ v9 + g) - dg
        d_q, d_v, _ = pin.computeRNEADerivatives(model, data, y9, v9, a9)
        tau = data.tau.copy()
        out.n[i] = tau - g
        out.dn[i] = _pitch_fixed(d_q, tau) - dg
        out.dnv[i] = d_v[:, 2:]
    return out


#: The generator of the toe model's root pitch on its world-axes translation rates: rotating the whole
#: robot by dα about the toe turns a root velocity (ẋ, ż) by E (ẋ, ż) dα, E (x, z) = (z, -x).
_ROOT_TURN = np.zeros((9, 9))
_ROOT_TURN[0, 1], _ROOT_TURN[1, 0] = 1.0, -1.0


def _pitch_fixed(d_q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Columns (θ_f, y) of a toe-model derivative ∂τ/∂q from Pinocchio's (9x9), at a state whose root
    translation rate and acceleration are zero: Pinocchio differentiates the composite root along its
    own moving frame, in which the world-axes root rows turn with the pitch, so its pitch column is
    ∂τ/∂θ + Eᵀ τ (E `_ROOT_TURN`; measured against central differences, and `tests/test_design_rotation`
    holds the result to them); the joint columns are the coordinates' own."""
    out = d_q[:, 2:].copy()
    out[:, 0] -= _ROOT_TURN.T @ tau
    return out


def toe_path_terms(biped: Biped, side: str, Q: np.ndarray, dQ: np.ndarray, ddQ: np.ndarray) -> PathTerms:
    """The rotation phase's zero dynamics at N samples of Q = (θ_f, q) (N x 7, q in role order) with
    their partials in (θ_f, q), (θ_f', q'), (θ_f'', q'') (7 columns): the pivot row r = (0, 0, 1) of the
    toe model's root rows (the moment about the toe) in place of the ZMP row, so `denominator` is
    m₀·Q_d', α = -(m₀·Q_d'' + b_c) / (m₀·Q_d'), β = -b_g / (m₀·Q_d') (`analysis.rotation_dynamics`),
    `f_w`, `f_0` the toe reaction (R_x, R_z), the pivot moment (zero on the path) and the torques."""
    p = toe_path_primitives(biped, side, Q, dQ, ddQ)
    return _row_terms(p, np.zeros(len(Q)), TOE_COLUMNS)


# -- the impact map with derivatives ---------------------------------------------------------------
@dataclass(frozen=True)
class ImpactTerms:
    """The impact at posture q (old roles), per unit of the pre-impact velocity, and the derivative of
    each in the posture: n = 6 columns (q̇⁻) with the old stance foot flat (`impact_terms`), n = 7
    ((θ̇_f, q̇)⁻) with it on its toe edge pitched by θ (`toe_impact_terms`).

    `Delta` (6xn): joint velocity after impact in the new, swapped roles; `impulse` (3xn) on the landing
    sole at its origin; `old_stance_rate` (3xn): the old stance foot's (ẋ, ż, ω) after impact, at its
    sole origin (flat) or its toe edge (on the toe), world axes; `landing_rate` (3xn): the landing sole's
    before it. `d_*` carry a trailing axis of n (∂/∂q, or ∂/∂(θ, q)).
    """

    Delta: np.ndarray
    impulse: np.ndarray
    old_stance_rate: np.ndarray
    landing_rate: np.ndarray
    d_Delta: np.ndarray
    d_impulse: np.ndarray
    d_old_stance_rate: np.ndarray
    d_landing_rate: np.ndarray


def impact_terms(biped: Biped, side: str, q: np.ndarray, chain: PlanarChain | None = None) -> ImpactTerms:
    """The impact map at q with its derivatives (module docstring), on the re-rooted floating model."""
    stance = biped.stance_model(side)
    model, data = stance.model, stance.data
    chain = chain or PlanarChain.of(biped, side)
    y9 = np.zeros(9)
    y9[3:] = StanceModel.to_native(np.asarray(q, dtype=float))
    Mf = pin.crba(model, data, y9)
    J2, dJ2 = chain.floating_jacobian(q)
    K = np.zeros((12, 12))
    K[:9, :9] = Mf
    K[:9, 9:] = -J2.T
    K[9:, :9] = J2
    T = np.zeros((9, N_JOINTS))
    T[3:] = _S
    rhs = np.zeros((12, N_JOINTS))
    rhs[:9] = Mf @ T
    lu = np.linalg.inv(K)  # 12 x 12, once: every right-hand side below shares it
    sol = lu @ rhs
    V, Lam = sol[:9], sol[9:]
    # ∂(M_f u)/∂q for each column u of T - V: RNEA's derivative at (y, 0, u) less the gravity's
    dg = pin.computeGeneralizedGravityDerivatives(model, data, y9)[:, 3:] @ _S
    zero = np.zeros(9)
    U = T - V
    dMU = np.empty((9, N_JOINTS, N_JOINTS))  # [row, column of U, ∂q]
    for i in range(N_JOINTS):
        d_q, _, _ = pin.computeRNEADerivatives(model, data, y9, zero, U[:, i])
        dMU[:, i, :] = d_q[:, 3:] @ _S - dg
    dJT_Lam = np.einsum("rjk,ri->jik", dJ2, Lam)  # ∂(J₂ᵀ Λ_i)/∂q_k: [row j, column i, k]
    dJ_V = np.einsum("rjk,ji->rik", dJ2, V)       # ∂J₂/∂q_k applied to V_i
    drhs = np.concatenate([dMU + dJT_Lam, -dJ_V], axis=0)  # (12, 6, 6)
    dsol = np.einsum("ab,bik->aik", lu, drhs)
    dV, dLam = dsol[:9], dsol[9:]
    joints = _S @ V[3:]
    d_joints = np.einsum("ab,bik->aik", _S, dV[3:])
    landing = J2 @ T
    d_landing = np.einsum("rjk,ji->rik", dJ2, T)
    return ImpactTerms(Delta=SWAP @ joints, impulse=Lam, old_stance_rate=V[:3], landing_rate=landing,
                       d_Delta=np.einsum("ab,bik->aik", SWAP, d_joints), d_impulse=dLam,
                       d_old_stance_rate=dV[:3], d_landing_rate=d_landing)


def toe_impact_terms(biped: Biped, side: str, theta: float, q: np.ndarray,
                     chain: PlanarChain | None = None) -> ImpactTerms:
    """The impact on the toe with its derivatives, on the toe model (`model.ToeModel`, floating): its root
    is the old stance toe edge, so the pre-impact map is T₇ = [0; 0; e_θ; S] (the toe at rest, the foot
    turning) and K [V; Λ] = [M_f T₇; 0], K = [[M_f, -J₂ᵀ], [J₂, 0]], as `impact_terms`, with
    K ∂[V; Λ] = [∂M_f (T₇ - V) + ∂J₂ᵀ Λ; -∂J₂ V] in (θ, q) (J₂: `PlanarChain.toe_floating_jacobian`).
    The same map as `analysis.toe_impact_map` (the floating model's), by another route."""
    toe = biped.toe_model(side)
    model, data = toe.model, toe.data
    chain = chain or PlanarChain.of(biped, side)
    y9 = np.zeros(9)
    y9[2] = theta
    y9[3:] = StanceModel.to_native(np.asarray(q, dtype=float))
    Mf = pin.crba(model, data, y9)
    Mf = np.triu(Mf) + np.triu(Mf, 1).T
    J2, dJ2 = chain.toe_floating_jacobian(q, theta, biped.description.toe_x)
    k = N_JOINTS + 1
    K = np.zeros((12, 12))
    K[:9, :9] = Mf
    K[:9, 9:] = -J2.T
    K[9:, :9] = J2
    T = np.zeros((9, k))
    T[2, 0] = 1.0
    T[3:, 1:] = _S
    rhs = np.zeros((12, k))
    rhs[:9] = Mf @ T
    lu = np.linalg.inv(K)
    sol = lu @ rhs
    V, Lam = sol[:9], sol[9:]
    dg = pin.computeGeneralizedGravityDerivatives(model, data, y9)[:, 3:] @ _S
    zero = np.zeros(9)
    U = T - V
    dMU = np.empty((9, k, k))  # [row, column of U, ∂(θ, q)]
    # θ turns the whole robot about the toe: the kinetic energy is invariant when the root's world-axes
    # rates turn with it, so ∂M_f/∂θ = -(Eᵀ M_f + M_f E) (E `_ROOT_TURN`)
    dMU[:, :, 0] = -(_ROOT_TURN.T @ Mf @ U + Mf @ _ROOT_TURN @ U)
    for i in range(k):
        d_q, _, _ = pin.computeRNEADerivatives(model, data, y9, zero, U[:, i])
        dMU[:, i, 1:] = d_q[:, 3:] @ _S - dg
    dJT_Lam = np.einsum("rjk,ri->jik", dJ2, Lam)
    dJ_V = np.einsum("rjk,ji->rik", dJ2, V)
    dsol = np.einsum("ab,bik->aik", lu, np.concatenate([dMU + dJT_Lam, -dJ_V], axis=0))
    dV, dLam = dsol[:9], dsol[9:]
    joints = _S @ V[3:]
    d_joints = np.einsum("ab,bik->aik", _S, dV[3:])
    return ImpactTerms(Delta=SWAP @ joints, impulse=Lam, old_stance_rate=V[:3], landing_rate=J2 @ T,
                          d_Delta=np.einsum("ab,bik->aik", SWAP, d_joints), d_impulse=dLam,
                          d_old_stance_rate=dV[:3], d_landing_rate=np.einsum("rjk,ji->rik", dJ2, T))


# -- forward-mode values ---------------------------------------------------------------------------
class Tangent:
    """A value with its Jacobian in the decision variables: `value` of shape S, `jac` of shape S + (n,)
    or None for a constant. Arithmetic follows the chain rule, so that one formula gives a margin on
    the optimiser's grid with its gradient and, on plain arrays (jac None), on the fine check grid."""

    __slots__ = ("value", "jac")
    __array_priority__ = 1000.0  # ndarray (op) Tangent defers to Tangent's reflected operators

    def __init__(self, value, jac=None):
        self.value = value if type(value) is np.ndarray else np.asarray(value, dtype=float)
        self.jac = jac if jac is None or type(jac) is np.ndarray else np.asarray(jac, dtype=float)

    @staticmethod
    def lift(x) -> "Tangent":
        """x as a Tangent (a constant if it is not one)."""
        return x if isinstance(x, Tangent) else Tangent(x)

    @property
    def shape(self) -> tuple[int, ...]:
        """The value's shape."""
        return self.value.shape

    def __len__(self) -> int:
        return len(self.value)

    def __getitem__(self, index) -> "Tangent":
        # indices address the value's axes, which lead the Jacobian's (no Ellipsis)
        return Tangent(self.value[index], None if self.jac is None else self.jac[index])

    def __neg__(self) -> "Tangent":
        return Tangent(-self.value, None if self.jac is None else -self.jac)

    def __add__(self, other) -> "Tangent":
        if not isinstance(other, Tangent):
            v = self.value + other
            return Tangent(v, None if self.jac is None else _sum_jac(np.shape(v), self.jac, None))
        o = other
        v = self.value + o.value
        return Tangent(v, _sum_jac(v.shape, self.jac, o.jac))

    __radd__ = __add__

    def __sub__(self, other) -> "Tangent":
        return self + (-Tangent.lift(other))

    def __rsub__(self, other) -> "Tangent":
        return Tangent.lift(other) + (-self)

    def __mul__(self, other) -> "Tangent":
        if not isinstance(other, Tangent):  # a constant: one product each
            v = self.value * other
            if self.jac is None:
                return Tangent(v)
            jac = self.jac * np.asarray(other, dtype=float)[..., None]
            return Tangent(v, _sum_jac(v.shape, jac, None))
        o = other
        v = self.value * o.value
        a = None if self.jac is None else self.jac * o.value[..., None]
        b = None if o.jac is None else self.value[..., None] * o.jac
        return Tangent(v, _sum_jac(v.shape, a, b))

    __rmul__ = __mul__

    def __truediv__(self, other) -> "Tangent":
        return self * Tangent.lift(other).reciprocal()

    def __rtruediv__(self, other) -> "Tangent":
        return Tangent.lift(other) * self.reciprocal()

    def reciprocal(self) -> "Tangent":
        """1 / x elementwise."""
        v = 1.0 / self.value
        return Tangent(v, None if self.jac is None else -(v * v)[..., None] * self.jac)

    def _unary(self, value, slope) -> "Tangent":
        return Tangent(value, None if self.jac is None else slope[..., None] * self.jac)

    def exp(self) -> "Tangent":
        """e^x elementwise."""
        e = np.exp(self.value)
        return self._unary(e, e)

    def log(self) -> "Tangent":
        """ln x elementwise."""
        return self._unary(np.log(self.value), 1.0 / self.value)

    def sqrt(self) -> "Tangent":
        """√x elementwise."""
        r = np.sqrt(self.value)
        return self._unary(r, 0.5 / r)

    def sin(self) -> "Tangent":
        """sin x elementwise."""
        return self._unary(np.sin(self.value), np.cos(self.value))

    def cos(self) -> "Tangent":
        """cos x elementwise."""
        return self._unary(np.cos(self.value), -np.sin(self.value))

    def maximum(self, floor: float) -> "Tangent":
        """max(x, floor) elementwise; the slope is 0 where the floor is taken."""
        keep = self.value > floor
        return self._unary(np.where(keep, self.value, floor), keep.astype(float))

    def sum(self, axis: int = -1) -> "Tangent":
        """Σ over one of the value's axes (the last by default)."""
        ax = axis % self.value.ndim
        return Tangent(self.value.sum(axis=ax), None if self.jac is None else self.jac.sum(axis=ax))

    def left(self, matrix: np.ndarray) -> "Tangent":
        """matrix @ x along x's first axis (a constant linear map: quadrature, interpolation)."""
        v = np.tensordot(matrix, self.value, axes=(1, 0))
        return Tangent(v, None if self.jac is None else np.tensordot(matrix, self.jac, axes=(1, 0)))

    def ravel(self) -> "Tangent":
        """The value flattened (its Jacobian to rows)."""
        if self.jac is None:
            return Tangent(self.value.ravel())
        return Tangent(self.value.ravel(), self.jac.reshape(self.value.size, -1))


def _sum_jac(shape: tuple[int, ...], a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """a + b broadcast to the value's `shape` + (n,) (either may be None: a constant's). Jacobians are
    never written in place, so an operand of the right shape is passed on as it is."""
    if a is None:
        a, b = b, None
        if a is None:
            return None
    if b is not None:
        out = a + b
    else:
        out = a
    full = shape + (a.shape[-1],)
    return out if out.shape == full else np.broadcast_to(out, full).copy()


def concatenate(parts) -> Tangent:
    """Concatenate 1-D Tangents (constants allowed) along their axis."""
    parts = [Tangent.lift(p).ravel() for p in parts]
    value = np.concatenate([p.value for p in parts])
    widths = {p.jac.shape[-1] for p in parts if p.jac is not None}
    if not widths:
        return Tangent(value)
    (n,) = widths
    jac = np.concatenate([p.jac if p.jac is not None else np.zeros((p.value.size, n)) for p in parts])
    return Tangent(value, jac)


def stack(parts) -> Tangent:
    """Stack scalar or equal-shape Tangents along a new first axis."""
    parts = [Tangent.lift(p) for p in parts]
    value = np.stack([p.value for p in parts])
    widths = {p.jac.shape[-1] for p in parts if p.jac is not None}
    if not widths:
        return Tangent(value)
    (n,) = widths
    jac = np.stack([p.jac if p.jac is not None else np.zeros(p.value.shape + (n,)) for p in parts])
    return Tangent(value, jac)


def matvec(matrix: Tangent, vector: Tangent) -> Tangent:
    """A @ v for a Tangent matrix (…, m, k) and vector (k): value A v, Jacobian ∂A v + A ∂v."""
    A, v = Tangent.lift(matrix), Tangent.lift(vector)
    value = A.value @ v.value
    a = None if A.jac is None else np.einsum("...ikx,k->...ix", A.jac, v.value)
    b = None if v.jac is None else np.einsum("...ik,kx->...ix", A.value, v.jac)
    return Tangent(value, _sum_jac(value.shape, a, b))


def dot(a: Tangent, b: Tangent) -> Tangent:
    """Σ a b over the last axis."""
    return (Tangent.lift(a) * Tangent.lift(b)).sum(axis=-1)
