// The flat-foot impact and the leg swap (`impact.impact`, docs/method.md "Impact and leg swap") in one
// extension call, `_stepper.Impact.solve`, for `impact.native_impact`; and the same impact with the
// stance foot on its toe edge (`impact.toe_impact`, docs/rotation.md), `Impact.solve_toe`, for
// `impact.native_toe_impact`.
//
// The Python route's statements in order, on the extension's copies of the biped's two models
// (`native.native_model`): `Biped.configuration` (forward kinematics of the fixed model, the stance
// sole's planar pose, the base that puts that sole flat at (stance_x, 0)); `Biped.soles`
// (computeJointJacobians, both soles' placements and LOCAL_WORLD_ALIGNED Jacobians, rows x, z, pitch);
// `Biped.velocity_map` (the base rows -J_b⁻¹ J_q by an LU with partial pivoting, as numpy's solve);
// `impact.floating_impact`: Pinocchio's impulseDynamics in its constraint-Jacobian form (the one
// `pin.impulseDynamics(model, data, q, v, J, r, damping)` binds, contact-dynamics.hpp: crba, then
// M's U D Uᵀ factorisation and the Cholesky of J M⁻¹ Jᵀ), whose crba also gives the kinetic energies,
// the old stance foot's heel and toe (`Biped.foot_points`), the admissibility values and the new
// stance state; and ṡ⁺ of eq. 32 (`Gait.path_sdot` at s = 0) from the gait's derivative stack.
// On the toe, two statements more, where the Python route has them: `Biped.toe_configuration` turns the
// flat configuration by θ about the toe edge at (stance_x + toe_x, 0) before the kinematics pass, and
// `Biped.toe_velocity_map`'s first column (r_z, -r_x, 1) θ̇ starts the base velocity's sums. The Python
// route's second kinematics pass at the same q_f (`Biped.velocity_map`'s `sole_jacobian`, then
// `floating_impact`'s `Biped.soles`) gives the same numbers as its first, so one serves here.
// Pinocchio's algorithms are the same code on the same numbers (q_f and the soles' poses come out bit
// for bit the Python route's); the base velocity's 3x3 solve, the small products and the energies sum
// in Eigen's order instead of LAPACK's and BLAS's (and the Python route's energies take `pin.crba`'s
// default LOCAL convention where impulseDynamics' WORLD one serves here), so the velocities, the
// impulse and what follows from them agree to round-off (tests/test_impact_native.py).

#include "_stepper_impact.hpp"
#include "_stepper_pin.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <pinocchio/algorithm/contact-dynamics.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include <Eigen/LU>

#include <array>
#include <cmath>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

namespace zmp_stepper {
namespace {

namespace py = pybind11;

constexpr int NJ = 6;  // actuated joints
constexpr int NV = 9;  // the floating model: planar base (x, z, pitch), then the joints
constexpr int NSIDES = 2;
using Vec3 = Eigen::Vector3d;
using Arr = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Indices = std::array<int, NJ>;

// (x, z, pitch) of a frame rotated about y only (`model.planar_pose`).
Vec3 planar_pose(const pin::SE3 & placement) {
  const auto & r = placement.rotation();
  const auto & t = placement.translation();
  return Vec3(t[0], t[2], std::atan2(r(0, 2), r(0, 0)));
}

// One stance side's ids: its sole on the floating and on the fixed model, and the role-ordered joints'
// indices into the fixed model's q and into the floating q_f and v_f.
struct SideIds {
  pin::FrameIndex sole = 0, fixed_sole = 0;
  Indices fixed_q{}, v{};
};

// The stance foot on its toe edge: its pitch θ [rad] (heel up) and rate θ̇ [rad/s].
struct Toe {
  double theta, dtheta;
};

// What one impact computes, in the order `native.flat_impact` returns it.
struct Outputs {
  double *q_f, *v_before, *v_after, *landing_pose, *landing_velocity, *impulse, *q, *dq, *lift;
  double stance_x, normal_impulse, friction_ratio, impulse_cop, ke_before, ke_after, sdot;
};

// The flat-foot impact of one biped (both stance sides): copies of its floating and fixed models,
// their Data and work arrays. `solve` runs without the GIL; a mutex keeps two threads from sharing the
// Data (walks of one biped on several threads, `simulate.simulate_many`).
class Impact {
 public:
  Impact(const Model & floating, const Model & fixed, const std::vector<int> & soles,
         const std::vector<int> & fixed_soles, const std::vector<std::vector<int>> & fixed_q,
         const std::vector<std::vector<int>> & v, double heel_x, double toe_x)
      : floating_(floating), fixed_(fixed), fdata_(floating_), xdata_(fixed_), heel_x_(heel_x), toe_x_(toe_x),
        q_f_(Eigen::VectorXd::Zero(NV)), fixed_config_(Eigen::VectorXd::Zero(fixed.nq)),
        v_before_(Eigen::VectorXd::Zero(NV)), J6_(6, NV), J1_(3, NV), J2_(3, NV) {
    if (floating_.nq != NV || floating_.nv != NV)
      throw std::invalid_argument("the floating model must have nq = nv = 9 (planar base and six joints)");
    if (fixed_.nq != NJ || fixed_.nv != NJ) throw std::invalid_argument("the fixed model must have nq = nv = 6");
    if (soles.size() != NSIDES || fixed_soles.size() != NSIDES || fixed_q.size() != NSIDES || v.size() != NSIDES)
      throw std::invalid_argument("one sole frame, fixed sole frame and index row per side (two sides)");
    for (int k = 0; k < NSIDES; ++k) {
      SideIds & ids = sides_[k];
      ids.sole = frame(floating_, soles[k], "sole");
      ids.fixed_sole = frame(fixed_, fixed_soles[k], "fixed sole");
      ids.fixed_q = indices(fixed_q[k], 0, fixed_.nq, "fixed q");
      // q_f's base is (0, 1, 2): the joints must fill the other six entries
      ids.v = indices(v[k], 3, NV, "joint v");
    }
  }

  // The impact of the swing sole of stance `side` (0 left, 1 right) at (q, q̇) in role order, the stance
  // sole flat at (stance_x, 0); `stack` a gait's derivative stack (18 x (d+1), highest power first) for
  // ṡ⁺, or None. Returns (q_f, v_f_before, v_f_after, landing_pose, landing_velocity, impulse, q, dq,
  // stance_x, normal_impulse, friction_ratio, impulse_cop, lift_velocity, KE before, KE after, sdot).
  py::tuple solve(int side, const Arr & q_in, const Arr & dq_in, double stance_x, const py::object & stack) {
    return run(side, q_in, dq_in, stance_x, stack, nullptr);
  }

  // The same impact with the stance foot on its toe edge, pitched θ and turning at θ̇ (`impact.toe_impact`):
  // q_f = `Biped.toe_configuration`, q̇_f⁻ = `Biped.toe_velocity_map` (θ̇, q̇). The same tuple as `solve`.
  py::tuple solve_toe(int side, double theta, const Arr & q_in, double dtheta, const Arr & dq_in, double stance_x,
                      const py::object & stack) {
    const Toe toe{theta, dtheta};
    return run(side, q_in, dq_in, stance_x, stack, &toe);
  }

 private:
  py::tuple run(int side, const Arr & q_in, const Arr & dq_in, double stance_x, const py::object & stack,
                const Toe * toe) {
    if (side < 0 || side >= NSIDES) throw std::out_of_range("side must be 0 (left) or 1 (right)");
    if (q_in.ndim() != 1 || q_in.shape(0) != NJ || dq_in.ndim() != 1 || dq_in.shape(0) != NJ)
      throw std::invalid_argument("q and dq must be 6-vectors (role order)");
    std::array<double, NJ> q, dq, tangent{};
    std::copy_n(q_in.data(), NJ, q.begin());
    std::copy_n(dq_in.data(), NJ, dq.begin());
    const bool with_gait = !stack.is_none();
    if (with_gait) {
      // q_d'(0): the constant terms (last column) of rows 6-11, which `Gait.path(0.0)[1]` returns exactly
      const Arr s = Arr::ensure(stack);
      if (!s || s.ndim() != 2 || s.shape(0) != 18 || s.shape(1) < 1)
        throw std::invalid_argument("the gait's derivative stack must be 18 x (degree + 1)");
      for (int i = 0; i < NJ; ++i) tangent[i] = s.at(NJ + i, s.shape(1) - 1);
    }
    Arr q_f(NV), v_before(NV), v_after(NV), landing_pose(3), landing_velocity(3), impulse(3), new_q(NJ),
        new_dq(NJ), lift(2);
    Outputs out{q_f.mutable_data(), v_before.mutable_data(), v_after.mutable_data(), landing_pose.mutable_data(),
                landing_velocity.mutable_data(), impulse.mutable_data(), new_q.mutable_data(), new_dq.mutable_data(),
                lift.mutable_data(), 0, 0, 0, 0, 0, 0, 0};
    {
      py::gil_scoped_release release;  // other walks' threads run meanwhile
      const std::lock_guard<std::mutex> lock(mutex_);
      compute(side, q, dq, stance_x, toe, with_gait ? &tangent : nullptr, out);
    }
    py::object sdot = with_gait ? py::object(py::float_(out.sdot)) : py::object(py::none());
    return py::make_tuple(q_f, v_before, v_after, landing_pose, landing_velocity, impulse, new_q, new_dq,
                          out.stance_x, out.normal_impulse, out.friction_ratio, out.impulse_cop, lift,
                          out.ke_before, out.ke_after, sdot);
  }

  static pin::FrameIndex frame(const Model & model, int id, const char * what) {
    if (id < 0 || id >= model.nframes)
      throw std::invalid_argument(std::string(what) + " frame " + std::to_string(id) + " is not a frame of its model");
    return static_cast<pin::FrameIndex>(id);
  }

  static Indices indices(const std::vector<int> & row, int lo, int hi, const char * what) {
    if (row.size() != NJ) throw std::invalid_argument(std::string(what) + " indices: six per side");
    Indices out{};
    for (int i = 0; i < NJ; ++i) {
      if (row[i] < lo || row[i] >= hi) throw std::invalid_argument(std::string(what) + " index out of range");
      for (int j = 0; j < i; ++j)
        if (row[j] == row[i]) throw std::invalid_argument(std::string(what) + " indices repeat");
      out[i] = row[i];
    }
    return out;
  }

  // Rows x, z, pitch of `frame`'s LOCAL_WORLD_ALIGNED Jacobian after computeJointJacobians.
  void sole_jacobian(pin::FrameIndex frame, Eigen::MatrixXd & J) {
    J6_.setZero();
    pin::getFrameJacobian(floating_, fdata_, frame, pin::LOCAL_WORLD_ALIGNED, J6_);
    J.row(0) = J6_.row(0);
    J.row(1) = J6_.row(2);
    J.row(2) = J6_.row(4);
  }

  // `toe` nullptr: the flat impact; otherwise the stance foot's pitch and rate on its toe edge.
  void compute(int side, const std::array<double, NJ> & q, const std::array<double, NJ> & dq, double stance_x,
               const Toe * toe, const std::array<double, NJ> * tangent, Outputs & out) {
    const SideIds & stance = sides_[side];
    const SideIds & landing = sides_[1 - side];

    // Biped.configuration: the stance sole relative to the torso on the fixed model, then the base
    // with base ∘ rel = (stance_x, 0, 0): pitch_b = -pitch_rel, p_b = p - R_y(pitch_b) p_rel
    for (int i = 0; i < NJ; ++i) fixed_config_[stance.fixed_q[i]] = q[i];
    forward_kinematics(fixed_, xdata_, fixed_config_);
    const Vec3 rel = planar_pose(frame_placement(fixed_, xdata_, stance.fixed_sole));
    const double th = -rel[2];
    const double c = std::cos(th), s = std::sin(th);
    q_f_[0] = stance_x - (c * rel[0] + s * rel[1]);
    q_f_[1] = -(-s * rel[0] + c * rel[1]);
    q_f_[2] = th;
    for (int i = 0; i < NJ; ++i) q_f_[stance.v[i]] = q[i];
    // the base velocity's first column: zero flat, `Biped.toe_velocity_map`'s (r_z, -r_x, 1) on the toe
    double turn[3] = {0.0, 0.0, 0.0};
    if (toe != nullptr) {
      // Biped.toe_configuration: turned by θ about the toe edge, R_y(θ)(x, z) = (c x + s z, -s x + c z)
      const double edge = stance_x + toe_x_;
      const double px = q_f_[0] - edge, pz = q_f_[1];
      const double ct = std::cos(toe->theta), st = std::sin(toe->theta);
      q_f_[0] = edge + ct * px + st * pz;
      q_f_[1] = -st * px + ct * pz;
      q_f_[2] = q_f_[2] + toe->theta;
      // Biped.toe_velocity_map: the base turns about the edge, (ω × r)_x = ω r_z, (ω × r)_z = -ω r_x
      const double rx = q_f_[0] - edge, rz = q_f_[1];
      turn[0] = rz;
      turn[1] = -rx;
      turn[2] = 1.0;
    }

    // Biped.soles: one kinematics pass, both soles' poses and Jacobians
    pin::computeJointJacobians(floating_, fdata_, q_f_);
    const Vec3 landing_pose = planar_pose(pin::updateFramePlacement(floating_, fdata_, landing.sole));
    const Vec3 old_pose = planar_pose(pin::updateFramePlacement(floating_, fdata_, stance.sole));
    sole_jacobian(stance.sole, J1_);
    sole_jacobian(landing.sole, J2_);

    // Biped.velocity_map: the base rows -J_b⁻¹ J_q with the stance sole still, applied to q̇ (on the toe,
    // after T₇'s first column times θ̇)
    Eigen::Matrix<double, 3, NJ> Jq;
    for (int i = 0; i < NJ; ++i) Jq.col(i) = J1_.col(stance.v[i]);
    const Eigen::Matrix<double, 3, NJ> solved = Eigen::PartialPivLU<Eigen::Matrix3d>(J1_.leftCols<3>()).solve(Jq);
    for (int r = 0; r < 3; ++r) {
      double acc = toe != nullptr ? turn[r] * toe->dtheta : 0.0;
      for (int i = 0; i < NJ; ++i) acc += -solved(r, i) * dq[i];
      v_before_[r] = acc;
    }
    for (int i = 0; i < NJ; ++i) v_before_[stance.v[i]] = dq[i];

    // impact.floating_impact: the landing sole's three velocities jump to zero
    const Vec3 landing_velocity = J2_ * v_before_;
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"  // "unsupported": the form the Python route calls
    const Eigen::VectorXd & v_after = pin::impulseDynamics(floating_, fdata_, q_f_, v_before_, J2_, 0.0, 0.0);
#pragma GCC diagnostic pop
    const Eigen::VectorXd & lam = fdata_.impulse_c;
    // impulseDynamics' crba left M_f's upper triangle in data.M
    M_ = fdata_.M;
    M_.triangularView<Eigen::StrictlyLower>() = M_.transpose().triangularView<Eigen::StrictlyLower>();
    out.ke_before = 0.5 * v_before_.dot(M_ * v_before_);
    out.ke_after = 0.5 * v_after.dot(M_ * v_after);

    // Biped.foot_points of the old stance sole: its heel and toe rise after the impact (ż > 0)
    const Vec3 old_velocity = J1_ * v_after;
    const double oc = std::cos(old_pose[2]);
    const double ds[2] = {heel_x_, toe_x_};
    for (int k = 0; k < 2; ++k) {
      const double r_x = oc * ds[k];  // R_y(pitch) (d, 0, 0) = (c d, -s d); ω e_y × r has z-part -ω r_x
      out.lift[k] = old_velocity[1] + old_velocity[2] * -r_x;
    }

    const double f_x = lam[0], f_z = lam[1], m_y = lam[2];
    out.normal_impulse = f_z;
    out.friction_ratio = f_z > 0.0 ? std::fabs(f_x) / f_z : std::numeric_limits<double>::infinity();
    out.impulse_cop = f_z != 0.0 ? -m_y / f_z : std::numeric_limits<double>::quiet_NaN();
    out.stance_x = landing_pose[0];

    for (int i = 0; i < NV; ++i) {
      out.q_f[i] = q_f_[i];
      out.v_before[i] = v_before_[i];
      out.v_after[i] = v_after[i];
    }
    for (int i = 0; i < 3; ++i) {
      out.landing_pose[i] = landing_pose[i];
      out.landing_velocity[i] = landing_velocity[i];
      out.impulse[i] = lam[i];
    }
    // the leg swap: the landing leg's joints first
    for (int i = 0; i < NJ; ++i) {
      out.q[i] = q_f_[landing.v[i]];
      out.dq[i] = v_after[landing.v[i]];
    }
    if (tangent != nullptr) {  // eq. 32: ṡ⁺ = q_d'(0)ᵀ q̇⁺ / |q_d'(0)|²
      double num = 0.0, den = 0.0;
      for (int i = 0; i < NJ; ++i) {
        num += (*tangent)[i] * out.dq[i];
        den += (*tangent)[i] * (*tangent)[i];
      }
      out.sdot = num / den;
    }
  }

  Model floating_, fixed_;
  Data fdata_, xdata_;
  double heel_x_, toe_x_;
  std::array<SideIds, NSIDES> sides_{};
  Eigen::VectorXd q_f_, fixed_config_, v_before_;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J6_;
  Eigen::MatrixXd J1_, J2_;  // the stance and landing soles' rows x, z, pitch
  Eigen::MatrixXd M_;
  std::mutex mutex_;
};

}  // namespace

void bind_impact(py::module_ & m) {
  py::class_<Impact>(m, "Impact",
                     "The landing sole's impact and the leg swap of one biped in one call, the stance foot flat "
                     "(`solve`, `impact.native_impact`) or on its toe edge (`solve_toe`, `impact.native_toe_impact`).")
      .def(py::init<const Model &, const Model &, const std::vector<int> &, const std::vector<int> &,
                    const std::vector<std::vector<int>> &, const std::vector<std::vector<int>> &, double, double>(),
           py::arg("floating"), py::arg("fixed"), py::arg("soles"), py::arg("fixed_soles"), py::arg("fixed_q"),
           py::arg("v"), py::arg("heel_x"), py::arg("toe_x"))
      .def("solve", &Impact::solve, py::arg("side"), py::arg("q"), py::arg("dq"), py::arg("stance_x"),
           py::arg("stack") = py::none(),
           "(q_f, v_f_before, v_f_after, landing_pose, landing_velocity, impulse, q, dq, stance_x, normal_impulse, "
           "friction_ratio, impulse_cop, lift_velocity, kinetic_energy_before, kinetic_energy_after, sdot) of the "
           "swing sole's impact for stance `side` (0 left, 1 right) at (q, dq) in role order; sdot None without "
           "a gait's derivative `stack`.")
      .def("solve_toe", &Impact::solve_toe, py::arg("side"), py::arg("theta"), py::arg("q"), py::arg("dtheta"),
           py::arg("dq"), py::arg("stance_x"), py::arg("stack") = py::none(),
           "`solve`'s tuple for the impact with the stance foot on its toe edge, pitched `theta` [rad] (heel up) "
           "and turning at `dtheta` [rad/s], the edge at (stance_x + toe_x, 0) (`impact.toe_impact`).");
}

}  // namespace zmp_stepper
