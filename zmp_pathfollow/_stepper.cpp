// The simulator's hot loop in C++ around Pinocchio's own algorithms (`zmp_pathfollow.native`).
//
// Everything dynamic comes from Pinocchio (crba, nonLinearEffects, aba, forward kinematics, frame
// placement) on copies of the Python models (`native.model_spec` -> `build_model`); this file holds
// only what a Python loop would spend microseconds on between those calls: the path polynomial, the
// finite-time feedback psi, eqs. 28-29, the plant's Cholesky solve on shared terms, the ground wrench
// rows and the RK4 combinations. `tests/test_fastpath.py` checks every output against the numpy
// reference route to round-off.
//
// Native state (20 values): x = (q9, v9, s, sdot) with q9 = (0, 0, 0, y), v9 = (0, 0, 0, ydot): the
// re-rooted stance model's own coordinates (`StanceModel`), root at rest at the stance sole.

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "_stepper_impact.hpp"
#include "_stepper_pin.hpp"

#include <Eigen/Cholesky>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>
#include <vector>

namespace py = pybind11;
namespace pin = pinocchio;
using zmp_stepper::Data;
using zmp_stepper::JointModel;
using zmp_stepper::JointModelComposite;
using zmp_stepper::Model;

namespace {

constexpr int NX = 20;             // native state size
constexpr int Y0 = 3, DY0 = 12;    // offsets of y and ydot
constexpr int S_IDX = 18, DS_IDX = 19;
constexpr int NJ = 6;              // actuated joints

using Mat6 = Eigen::Matrix<double, NJ, NJ>;
using Vec6 = Eigen::Matrix<double, NJ, 1>;
using State = std::array<double, NX>;
using Arr = py::array_t<double, py::array::c_style | py::array::forcecast>;

// Raised (as `zmp_pathfollow._stepper.Singular`) when eq. 28's denominator vanishes; the law keeps
// the denominator and its scale for the Python side's `ControlError`.
struct Singular : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct ModelError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

JointModel axis_joint(const std::string & kind) {
  if (kind == "RX") return pin::JointModelRX();
  if (kind == "RY") return pin::JointModelRY();
  if (kind == "RZ") return pin::JointModelRZ();
  if (kind == "PX") return pin::JointModelPX();
  if (kind == "PY") return pin::JointModelPY();
  if (kind == "PZ") return pin::JointModelPZ();
  throw ModelError("unsupported joint type '" + kind + "' (RX, RY, RZ, PX, PY, PZ or a '+' composite of them)");
}

JointModel make_joint(const std::string & kind) {
  if (kind.find('+') == std::string::npos) return axis_joint(kind);
  JointModelComposite composite;
  std::size_t start = 0;
  while (true) {
    const std::size_t end = kind.find('+', start);
    composite.addJoint(axis_joint(kind.substr(start, end - start)));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return composite;
}

pin::SE3 se3(const Eigen::Matrix3d & rotation, const Eigen::Vector3d & translation) {
  return pin::SE3(rotation, translation);
}

// A Pinocchio model from `native.model_spec`: joints as (kind, parent, rotation, translation, mass,
// lever, rotational inertia about the centre of mass), frames as (name, type, parent joint, rotation,
// translation), the armature (nv) and the gravity 6-vector (linear, angular).
using JointSpec = std::tuple<std::string, int, Eigen::Matrix3d, Eigen::Vector3d, double, Eigen::Vector3d,
                             Eigen::Matrix3d>;
using FrameSpec = std::tuple<std::string, int, int, Eigen::Matrix3d, Eigen::Vector3d>;

Model build_model(const std::vector<JointSpec> & joints, const std::vector<FrameSpec> & frames,
                       const Eigen::VectorXd & armature, const Eigen::Matrix<double, 6, 1> & gravity) {
  Model model;
  int index = 1;
  for (const auto & [kind, parent, rotation, translation, mass, lever, inertia] : joints) {
    if (parent < 0 || parent >= index)
      throw ModelError("joint " + std::to_string(index) + " has parent " + std::to_string(parent)
                       + ", not an earlier joint");
    const auto id = model.addJoint(static_cast<pin::JointIndex>(parent), make_joint(kind),
                                   se3(rotation, translation), "joint_" + std::to_string(index));
    model.appendBodyToJoint(id, pin::Inertia(mass, lever, inertia), pin::SE3::Identity());
    ++index;
  }
  for (const auto & [name, type, parent, rotation, translation] : frames) {
    if (parent < 0 || parent >= index)
      throw ModelError("frame '" + name + "' has parent joint " + std::to_string(parent) + ", not a joint");
    const int before = model.nframes;
    model.addFrame(pin::Frame(name, static_cast<pin::JointIndex>(parent), se3(rotation, translation),
                              static_cast<pin::FrameType>(type)));
    // addFrame returns an existing frame of the same name and type instead: indices would shift
    if (model.nframes != before + 1)
      throw ModelError("frame '" + name + "' repeats the name and type of an earlier frame");
  }
  if (armature.size() != model.nv)
    throw ModelError("armature has " + std::to_string(armature.size()) + " values for nv = "
                     + std::to_string(model.nv));
  model.armature = armature;
  model.gravity = pin::Motion(gravity);
  return model;
}


// psi(e, edot) of the finite-time feedback (controller.finite_time_feedback), for N joints at once:
//   phi = e + sign(eps edot) |eps edot|^(2-nu) / (2-nu),
//   psi = (sign(eps edot) |eps edot|^nu + sign(phi) |phi|^(nu/(2-nu))) / eps^2.
// The powers are exp(p log a) and |eps edot|^(2-nu) is |eps edot|^2 / |eps edot|^nu: four log or exp
// per joint instead of three pows, 145 against 300 ns for six joints on this machine (pow was the
// law's largest cost after Pinocchio's), equal to round-off (a few ulp); a = 0 gives 0 exactly. (Eigen
// evaluates the selects element by element with the scalar log and exp; its packet log and exp,
// measured, were slower than glibc's.)
template <int N>
void feedback(const double * e_in, const double * de_in, double nu, double epsilon, double * psi_out) {
  using A = Eigen::Array<double, N, 1>;
  const Eigen::Map<const A> e(e_in), de(de_in);
  const double e2 = 2.0 - nu;
  const A yv = epsilon * de, ay = yv.abs(), sy = yv.sign();
  const A ay_nu = (ay == 0.0).select(0.0, (nu * ay.log()).exp());
  const A ay_e2 = (ay == 0.0).select(0.0, ay * ay / ay_nu);
  const A phi = e + sy * ay_e2 / e2, aphi = phi.abs();
  const A phi_pow = (aphi == 0.0).select(0.0, ((nu / e2) * aphi.log()).exp());
  Eigen::Map<A> psi(psi_out);
  psi = (sy * ay_nu + phi.sign() * phi_pow) * (1.0 / (epsilon * epsilon));
}

// The sddot that zeroes a row a.qddot + b on the commanded qddot = q_d' sddot + v (eq. 28), over n coordinates:
// sddot = -(a.v + b) / den, den = a.q_d'; keeps den and its scale |a| |q_d'|, and throws Singular when
// |den| <= tol scale (the one guard of the ZMP row and of the rotation phase's pivot row).
inline double row_acceleration(const double * a, double b, const double * dqd, const double * v, int n, double tol,
                               double & den, double & scale, const char * what) {
  double num = b, aa = 0.0, tt = 0.0;
  den = 0.0;
  for (int j = 0; j < n; ++j) {
    den += a[j] * dqd[j];
    num += a[j] * v[j];
    aa += a[j] * a[j];
    tt += dqd[j] * dqd[j];
  }
  scale = std::sqrt(aa * tt);
  if (!(std::fabs(den) > tol * scale)) throw Singular(what);
  return -num / den;
}

// The 18 rows of a path stack (y_d, y_d', y_d'', highest power first) at s, by Horner: all rows at
// once, column by column (the rows' chains are independent, so they vectorise).
inline void path_rows(const Eigen::MatrixXd & stack, double s, double * p) {
  Eigen::Map<Eigen::Matrix<double, 18, 1>> acc(p);
  acc.setZero();
  for (Eigen::Index c = 0; c < stack.cols(); ++c) acc = acc * s + stack.col(c);
}

// The controller of one stance side on its re-rooted floating model (`controller.NativeLaw`): the ZMP
// law, or with `clock` the time-tracking baseline (`controller.TimeTracking`), whose sddot is the
// orbit's own zero dynamics, eq. 28 at the path's state (y_d(s), y_d'(s) sdot) with v = y_d'' sdot^2.
struct Law {
  Model model;
  Data data;
  Eigen::MatrixXd stack;  // 18 x (d+1), highest power first: rows y_d, y_d', y_d''
  double zmp_start, zmp_slope, nu, epsilon, singular_tol;
  bool clock;
  double zmp_s_max;  // l_d stops at s = zmp_s_max (a rotation gait's s_r: the toe), +inf otherwise
  double last_den = 0.0, last_scale = 0.0, last_s = 0.0;  // of the last evaluation
  Vec6 ddy = Vec6::Zero();  // the last evaluation's commanded yddot = y_d' sddot + v (eq. 28)
  Eigen::VectorXd q9, v9;

  Law(const Model & m, const Eigen::MatrixXd & stack_, double zmp_start_, double zmp_slope_, double nu_,
      double epsilon_, double singular_tol_, bool clock_, double zmp_s_max_)
      : model(m), data(m), stack(stack_), zmp_start(zmp_start_), zmp_slope(zmp_slope_), nu(nu_),
        epsilon(epsilon_), singular_tol(singular_tol_), clock(clock_), zmp_s_max(zmp_s_max_), q9(Eigen::VectorXd::Zero(9)),
        v9(Eigen::VectorXd::Zero(9)) {
    if (model.nq != 9 || model.nv != 9) throw ModelError("the controller model must have nq = nv = 9");
    if (stack.rows() != 18 || stack.cols() < 1) throw ModelError("the path stack must be 18 x (degree + 1)");
  }

  // M_f (upper triangle, as crba leaves it) at (i, j).
  double M(int i, int j) const { return i <= j ? data.M(i, j) : data.M(j, i); }

  // crba and nonLinearEffects at q9 = (0, 0, 0, y), v9 = (0, 0, 0, ydot) into `data`.
  void terms(const double * y, const double * dy) {
    for (int i = 0; i < NJ; ++i) {
      q9[3 + i] = y[i];
      v9[3 + i] = dy[i];
    }
    zmp_stepper::crba(model, data, q9);
    zmp_stepper::nonlinear_effects(model, data, q9, v9);
  }

  // Eq. 28 on the terms in `data`: sddot = -(a.v + b) / (a.y_d') with a = M_f[2, 3:] + l_d M_f[1, 3:],
  // b = h_f[2] + l_d h_f[1] (M_y + l_d F_z = a yddot + b). Throws Singular when |a.y_d'| <= tol |a| |y_d'|.
  double path_acceleration(const double * dyd, const double * v, double l_d) {
    const Eigen::VectorXd & hf = data.nle;
    double a[NJ];
    for (int j = 0; j < NJ; ++j) a[j] = M(2, 3 + j) + l_d * M(1, 3 + j);
    return row_acceleration(a, hf[2] + l_d * hf[1], dyd, v, NJ, singular_tol, last_den, last_scale,
                            "eq. 28 denominator vanishes");
  }

  // Eqs. 17-29 at x: e = y_d(s) - y, edot = y_d' sdot - ydot, v = y_d'' sdot^2 + psi(e, edot), sddot of
  // eq. 28 (at x, or with `clock` at the path's state), tau_y = M_f[3:, 3:] (y_d' sddot + v) + h_f[3:]
  // at x. One crba and one nonLinearEffects (two with `clock`); leaves x's M_f, h_f in `data` for the plant.
  double command(const double * x, double * tau) {
    const double s = x[S_IDX], ds = x[DS_IDX];
    last_s = s;
    double p[18];
    path_rows(stack, s, p);
    const double l_d = zmp_start + zmp_slope * std::min(s, zmp_s_max);
    double sddot = 0.0;
    if (clock) {
      double dy_path[NJ], ff[NJ];
      for (int j = 0; j < NJ; ++j) {
        dy_path[j] = p[6 + j] * ds;
        ff[j] = p[12 + j] * (ds * ds);
      }
      terms(p, dy_path);
      sddot = path_acceleration(p + 6, ff, l_d);
    }
    terms(x + Y0, x + DY0);
    double v[NJ], e[NJ], de[NJ];
    for (int j = 0; j < NJ; ++j) {
      e[j] = p[j] - x[Y0 + j];
      de[j] = p[6 + j] * ds - x[DY0 + j];
    }
    feedback<NJ>(e, de, nu, epsilon, v);
    for (int j = 0; j < NJ; ++j) v[j] += p[12 + j] * (ds * ds);
    if (!clock) sddot = path_acceleration(p + 6, v, l_d);
    for (int j = 0; j < NJ; ++j) ddy[j] = p[6 + j] * sddot + v[j];
    const Eigen::VectorXd & hf = data.nle;
    for (int i = 0; i < NJ; ++i) {
      double acc = hf[3 + i];
      for (int j = 0; j < NJ; ++j) acc += M(3 + i, 3 + j) * ddy[j];
      tau[i] = acc;
    }
    return sddot;
  }
};

// The rotation phase's law of one stance side (`Controller.compute_rotation`) on the model rooted at the
// toe edge (`model.ToeModel`): the state is the native layout with the root's pitch slot (index 2) the
// foot's pitch theta and its rate at index 11; the path is (theta_d, y_d), theta_d a polynomial in
// sigma = s - s_r (zero before s_r), and the pivot row m0 = M_f[2, 2:] takes the ZMP row's place:
//   sddot = -(m0.v + h_f[2]) / (m0.Q_d'),   tau_y = M_f[3:, 2:] (Q_d' sddot + v) + h_f[3:].
struct RotationLaw {
  Model model;
  Data data;
  Eigen::MatrixXd stack;  // 18 x (d+1): y_d, y_d', y_d'' (as `Law`)
  Eigen::VectorXd pitch;  // theta_d's coefficients in sigma, highest first, down to the constant
  double s_r, nu, epsilon, singular_tol;
  double last_den = 0.0, last_scale = 0.0, last_s = 0.0;
  Eigen::VectorXd q9, v9;

  RotationLaw(const Model & m, const Eigen::MatrixXd & stack_, const Eigen::VectorXd & pitch_, double s_r_,
              double nu_, double epsilon_, double singular_tol_)
      : model(m), data(m), stack(stack_), pitch(pitch_), s_r(s_r_), nu(nu_), epsilon(epsilon_),
        singular_tol(singular_tol_), q9(Eigen::VectorXd::Zero(9)), v9(Eigen::VectorXd::Zero(9)) {
    if (model.nq != 9 || model.nv != 9) throw ModelError("the toe model must have nq = nv = 9");
    if (stack.rows() != 18 || stack.cols() < 1) throw ModelError("the path stack must be 18 x (degree + 1)");
    if (pitch.size() < 3) throw ModelError("the pitch polynomial needs its sigma^1 and sigma^0 terms");
  }

  double M(int i, int j) const { return i <= j ? data.M(i, j) : data.M(j, i); }

  double command(const double * x, double * tau) {
    const double s = x[S_IDX], ds = x[DS_IDX];
    last_s = s;
    double p[18];
    path_rows(stack, s, p);
    // theta_d and its two derivatives by Horner on sigma (zero in the flat phase)
    double th = 0.0, dth = 0.0, ddth = 0.0;
    const double sigma = s - s_r;
    if (sigma >= 0.0) {
      for (int c = 0; c < pitch.size(); ++c) {
        ddth = ddth * sigma + 2.0 * dth;
        dth = dth * sigma + th;
        th = th * sigma + pitch[c];
      }
    }
    const double Qd[7] = {th, p[0], p[1], p[2], p[3], p[4], p[5]};
    const double dQd[7] = {dth, p[6], p[7], p[8], p[9], p[10], p[11]};
    const double ddQd[7] = {ddth, p[12], p[13], p[14], p[15], p[16], p[17]};
    const double Q[7] = {x[2], x[Y0], x[Y0 + 1], x[Y0 + 2], x[Y0 + 3], x[Y0 + 4], x[Y0 + 5]};
    const double dQ[7] = {x[11], x[DY0], x[DY0 + 1], x[DY0 + 2], x[DY0 + 3], x[DY0 + 4], x[DY0 + 5]};
    for (int i = 0; i < 7; ++i) {
      q9[2 + i] = Q[i];
      v9[2 + i] = dQ[i];
    }
    zmp_stepper::crba(model, data, q9);
    zmp_stepper::nonlinear_effects(model, data, q9, v9);
    const Eigen::VectorXd & hf = data.nle;
    double v[7], m0[7], e[7], de[7];
    for (int j = 0; j < 7; ++j) {
      e[j] = Qd[j] - Q[j];
      de[j] = dQd[j] * ds - dQ[j];
      m0[j] = M(2, 2 + j);
    }
    feedback<7>(e, de, nu, epsilon, v);
    for (int j = 0; j < 7; ++j) v[j] += ddQd[j] * (ds * ds);
    const double sddot = row_acceleration(m0, hf[2], dQd, v, 7, singular_tol, last_den, last_scale,
                                          "eq. 28 denominator (pivot row) vanishes");
    for (int i = 0; i < NJ; ++i) {
      double acc = hf[3 + i];
      for (int j = 0; j < 7; ++j) acc += M(3 + i, 2 + j) * (dQd[j] * sddot + v[j]);
      tau[i] = acc;
    }
    return sddot;
  }
};

// The plant of one stance side: its re-rooted floating model (ground wrench, swing sole, the torso
// CoM's Jacobian) and the welded one (ABA with the stance foot fixed).
struct Plant {
  Model floating, welded;
  Data fdata, jdata, wdata;
  pin::FrameIndex sole_floating, sole_welded, torso_floating, base_floating;
  Eigen::VectorXd q9, v9, qj, y, dy, tau;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J;
  Eigen::Matrix<double, 9, 1> g;  // J_t^T F on the floating model: root rows, then y's

  Plant(const Model & f, const Model & w, int sole_f, int sole_w, int torso_f, int base_f)
      : floating(f), welded(w), fdata(f), jdata(f), wdata(w), sole_floating(static_cast<pin::FrameIndex>(sole_f)),
        sole_welded(static_cast<pin::FrameIndex>(sole_w)), torso_floating(static_cast<pin::FrameIndex>(torso_f)),
        base_floating(static_cast<pin::FrameIndex>(base_f)), q9(Eigen::VectorXd::Zero(9)), v9(Eigen::VectorXd::Zero(9)), qj(Eigen::VectorXd::Zero(9)), y(NJ), dy(NJ),
        tau(NJ), J(6, 9),
        g(Eigen::Matrix<double, 9, 1>::Zero()) {
    if (floating.nv != 9 || welded.nv != NJ) throw ModelError("the plant models must have nv = 9 and 6");
    if (sole_floating >= floating.frames.size() || sole_welded >= welded.frames.size()
        || torso_floating >= floating.frames.size() || base_floating >= floating.frames.size())
      throw ModelError("swing sole, torso or base frame index out of range");
  }

  // g = J_t,f^T F at x: the x and z rows of the torso CoM frame's Jacobian (LOCAL_WORLD_ALIGNED, on
  // its own Data so that the floating model's crba and nle results stay untouched).
  const Eigen::Matrix<double, 9, 1> & torso_force(const double * x, const double * force) {
    for (int i = 0; i < NJ; ++i) qj[3 + i] = x[Y0 + i];
    zmp_stepper::frame_jacobian(floating, jdata, qj, torso_floating, J);
    g = J.row(0).transpose() * force[0] + J.row(2).transpose() * force[1];
    return g;
  }

  void load(const double * x) {
    for (int i = 0; i < NJ; ++i) {
      y[i] = x[Y0 + i];
      dy[i] = x[DY0 + i];
    }
  }
};

// What one grid sample hands to the Python loop.
struct Sample {
  Vec6 tau;          // what the plant receives: the command clipped to the torque limit
  double sddot;
  double wrench[3];  // F_x, F_z, M_y at the stance sole
  double pose[3];    // swing sole x, z, pitch relative to the stance sole
  double base[3];    // the floating base (the torso link) x, z, pitch relative to the stance sole
  bool saturated;    // whether the limit clipped the command
};

enum Mode : int { CONTINUOUS = 0, HOLD = 1, CONTROL_AND_HOLD = 2 };

Arr tau_array(const Vec6 & tau) {
  Arr out(NJ);
  std::copy(tau.data(), tau.data() + NJ, out.mutable_data());
  return out;
}

// The results Python reads: struct sequences (the C type of os.stat_result), tuples with named fields,
// so that each field is read by name at the cost of a tuple item (a pybind11 property costs 3x more,
// and the loop reads a dozen fields per grid sample).
#define ZMP_SAMPLE_FIELDS                                                 \
  {"tau", "tau_y, the command in native order [N m]"},                  \
  {"sddot", "s double dot [1/s^2]"},                                    \
  {"f_x", "ground force F_x on the stance foot [N]"},                   \
  {"f_z", "ground force F_z on the stance foot [N]"},                   \
  {"m_y", "ground moment M_y at the stance sole [N m]"},                \
  {"sole_x", "swing sole x relative to the stance sole [m]"},           \
  {"sole_z", "swing sole height [m]"},                                  \
  {"pitch", "swing sole pitch [rad]"},                                  \
  {"saturated", "whether the torque limit clipped the command"},        \
  {"tau_max", "max |tau| the plant receives [N m]"},                    \
  {"base", "(x, z, pitch) of the floating base relative to the stance sole [m, m, rad]"}
PyStructSequence_Field sample_fields[] = {ZMP_SAMPLE_FIELDS, {nullptr, nullptr}};
PyStructSequence_Field step_fields[] = {ZMP_SAMPLE_FIELDS,
                                        {"x", "the native state after the RK4 step"},
                                        {"finite", "whether every value of x is finite"},
                                        {nullptr, nullptr}};
#undef ZMP_SAMPLE_FIELDS
PyStructSequence_Desc sample_desc = {"zmp_pathfollow._stepper.SampleResult",
                                     "A grid sample: command, plant wrench at the stance sole, swing sole.",
                                     sample_fields, 11};
PyStructSequence_Desc step_desc = {"zmp_pathfollow._stepper.StepResult",
                                   "A grid sample and the RK4 step from it.", step_fields, 13};
PyTypeObject * sample_type = nullptr;
PyTypeObject * step_type = nullptr;

// The sample's fields into a new result of `type` (SampleResult or StepResult, whose last two are set by the caller).
PyObject * new_result(PyTypeObject * type, const Sample & s) {
  PyObject * r = PyStructSequence_New(type);
  if (r == nullptr) throw py::error_already_set();
  PyStructSequence_SetItem(r, 0, tau_array(s.tau).release().ptr());
  const double values[] = {s.sddot, s.wrench[0], s.wrench[1], s.wrench[2], s.pose[0], s.pose[1], s.pose[2]};
  for (int i = 0; i < 7; ++i) PyStructSequence_SetItem(r, 1 + i, PyFloat_FromDouble(values[i]));
  PyStructSequence_SetItem(r, 8, PyBool_FromLong(s.saturated));
  PyStructSequence_SetItem(r, 9, PyFloat_FromDouble(s.tau.cwiseAbs().maxCoeff()));
  PyObject * base = Py_BuildValue("(ddd)", s.base[0], s.base[1], s.base[2]);
  if (base == nullptr) {
    Py_DECREF(r);
    throw py::error_already_set();
  }
  PyStructSequence_SetItem(r, 10, base);
  return r;
}

py::object sample_result(const Sample & s) { return py::reinterpret_steal<py::object>(new_result(sample_type, s)); }

py::object step_result(const Sample & s, Arr x_new, bool finite) {
  PyObject * r = new_result(step_type, s);
  PyStructSequence_SetItem(r, 11, x_new.release().ptr());
  PyStructSequence_SetItem(r, 12, PyBool_FromLong(finite));
  return py::reinterpret_steal<py::object>(r);
}

// The ground wrench (F_x, F_z, M_y) = M_f[:3, 3:] yddot + h_f[:3] (the root rows of M_f, h_f).
void ground_wrench(const Eigen::MatrixXd & Mf, const Eigen::VectorXd & hf, const Vec6 & ddy, double * wrench) {
  for (int r = 0; r < 3; ++r) wrench[r] = Mf.block<1, NJ>(r, 3).dot(ddy) + hf[r];
}

// yddot = M_y^-1 (tau - h_y) from M_f (upper triangle) and h_f of a floating-model evaluation at this
// state, and the ground wrench if `wrench` is given.
void solve_from_terms(const Eigen::MatrixXd & Mf, const Eigen::VectorXd & hf, const Vec6 & tau, Vec6 & ddy,
                      double * wrench) {
  const Mat6 My = Mf.bottomRightCorner<NJ, NJ>().selfadjointView<Eigen::Upper>();
  Eigen::LLT<Mat6> llt(My);
  ddy = llt.solve(tau - hf.tail<NJ>());
  if (wrench != nullptr) ground_wrench(Mf, hf, ddy, wrench);
}

void swing_pose(const Model & model, Data & data, pin::FrameIndex frame, double * pose) {
  const pin::SE3 & oMf = zmp_stepper::frame_placement(model, data, frame);
  const auto & R = oMf.rotation();
  pose[0] = oMf.translation()[0];
  pose[1] = oMf.translation()[2];
  pose[2] = std::atan2(R(0, 2), R(0, 0));
}

// The held command of a Python call in `mode` (checked there; zeros where the mode computes its own).
Vec6 held(int mode, const std::optional<Arr> & hold_tau) {
  if (mode != CONTINUOUS && mode != HOLD && mode != CONTROL_AND_HOLD)
    throw std::invalid_argument("mode must be 0 (continuous), 1 (hold) or 2 (control and hold)");
  if (mode != HOLD) return Vec6::Zero();
  if (!hold_tau || hold_tau->ndim() != 1 || hold_tau->shape(0) != NJ)
    throw std::invalid_argument("a held command needs tau with 6 values");
  return Eigen::Map<const Vec6>(hold_tau->data());
}

// A root of f on [a, b], f(a) and f(b) of opposite signs or one of them zero, by Brent's method (R. P.
// Brent, Algorithms for Minimization without Derivatives, 1973, ch. 4): inverse quadratic interpolation
// (the secant while only two points are known) inside the bracket [b, c] that holds the root, bisection
// whenever that step would not shrink the bracket fast enough; done once |c - b| / 2 <= tol = (xtol +
// rtol |b|) / 2 (scipy's brentq stops at < the same tol). The reference route's `simulate.brent_root`
// is this statement for statement, so both routes' searches take the same evaluations, counted into
// `evaluations` (both ends included).
template <typename F>
double brent_root(F && f, double a, double b, double xtol, double rtol, int max_iter, int & evaluations) {
  double fa = f(a), fb = f(b);
  evaluations += 2;
  if (fa == 0.0) return a;
  if (fb == 0.0) return b;
  if ((fa > 0.0) == (fb > 0.0)) throw std::invalid_argument("Brent's method needs f(a) and f(b) of opposite signs");
  double c = a, fc = fa, d = b - a, e = d;
  for (int i = 0; i < max_iter; ++i) {
    if ((fb > 0.0) == (fc > 0.0)) {  // the root left [b, c]: the bracket is [a, b] again
      c = a;
      fc = fa;
      d = e = b - a;
    }
    if (std::fabs(fc) < std::fabs(fb)) {  // b the best estimate
      a = b;
      b = c;
      c = a;
      fa = fb;
      fb = fc;
      fc = fa;
    }
    const double tol = 0.5 * (xtol + rtol * std::fabs(b));
    const double m = 0.5 * (c - b);
    if (fb == 0.0 || std::fabs(m) <= tol) return b;
    if (std::fabs(e) < tol || std::fabs(fa) <= std::fabs(fb)) {
      d = e = m;  // the last steps did not shrink |f|: bisect
    } else {
      const double sr = fb / fa;
      double p, q;
      if (a == c) {  // secant through a and b
        p = 2.0 * m * sr;
        q = 1.0 - sr;
      } else {  // inverse quadratic through a, b and c
        const double qa = fa / fc, rb = fb / fc;
        p = sr * (2.0 * m * qa * (qa - rb) - (b - a) * (rb - 1.0));
        q = (qa - 1.0) * (rb - 1.0) * (sr - 1.0);
      }
      if (p > 0.0)
        q = -q;
      else
        p = -p;
      // accept the step if it lands inside the bracket's inner three quarters and shrinks faster than
      // the step before last
      if (2.0 * p < std::min(3.0 * m * q - std::fabs(tol * q), std::fabs(e * q))) {
        e = d;
        d = p / q;
      } else {
        d = e = m;
      }
    }
    a = b;
    fa = fb;
    b += std::fabs(d) > tol ? d : (m > 0.0 ? tol : -tol);
    fb = f(b);
    ++evaluations;
  }
  throw std::runtime_error("Brent's method did not converge in " + std::to_string(max_iter) + " iterations");
}

// `simulate.TOUCHDOWN_XTOL` and the relative tolerance and iteration cap of `Run.locate_touchdown`.
constexpr double TOUCHDOWN_XTOL = 1e-14;
constexpr double TOUCHDOWN_RTOL = 4.0 * std::numeric_limits<double>::epsilon();
constexpr int TOUCHDOWN_MAX_ITER = 200;

// What the flat phase's and the rotation phase's closed loops share (`Stepper`, `RotationStepper`):
// torque limits, the torso force, the Python entry points and the RK4 step around the derived class's
// `grid_sample` and `derivative`.
template <typename Derived>
class StepperBase {
 public:
  explicit StepperBase(bool shared) : shared_(shared) {
    for (auto & limit : limits_) limit.setConstant(std::numeric_limits<double>::infinity());
  }

  // |tau_y| <= limit (native order, > 0) on what the plant of stance `side` receives.
  void set_torque_limit(int side, const Arr & limit) {
    if (limit.ndim() != 1 || limit.shape(0) != NJ) throw std::invalid_argument("a torque limit has 6 values");
    for (int i = 0; i < NJ; ++i) {
      if (!(limit.data()[i] > 0.0)) throw std::invalid_argument("a torque limit must be positive");
      limits_[check_side(side)][i] = limit.data()[i];
    }
  }

  // The grid sample at x (controller or held command, the plant's acceleration, wrench and swing sole),
  // then one RK4 step of length h from x.
  py::object advance(int side, const Arr & x_in, double h, int mode, const std::optional<Arr> & hold_tau,
                     double hold_sddot) {
    Sample sample;
    Arr out(NX);
    const Vec6 hold = held(mode, hold_tau);
    const State x = load(x_in);
    double * x_new = out.mutable_data();
    bool finite;
    {
      py::gil_scoped_release release;  // other walks' threads run meanwhile (`simulate.simulate_many`)
      finite = sample_and_step(side, x, h, mode, &hold, hold_sddot, sample, x_new);
    }
    return step_result(sample, out, finite);
  }

  // The grid sample alone.
  py::object sample(int side, const Arr & x_in, int mode, const std::optional<Arr> & hold_tau, double hold_sddot) {
    const State x = load(x_in);
    Sample s;
    const Vec6 hold = held(mode, hold_tau);
    sample_at(check_side(side), x, mode, &hold, hold_sddot, s);
    return sample_result(s);
  }

  void sample_at(int side, const State & x, int mode, const Vec6 * hold_tau, double hold_sddot, Sample & out) {
    State k1;
    self().grid_sample(side, x, mode, hold_tau, hold_sddot, out, k1);
  }

  // The law of stance `side` at the (measured) state x: (tau, sddot), unclipped (`Integrator.command`).
  double command(int side, const State & x, Vec6 & tau) { return self().law(side).command(x.data(), tau.data()); }

  // One RK4 step of length h from x, its first stage recomputed as `advance` computes it.
  py::object step(int side, const Arr & x_in, double h, int mode, const std::optional<Arr> & hold_tau,
                  double hold_sddot) {
    return advance(side, x_in, h, mode, hold_tau, hold_sddot);
  }

  bool shared() const { return shared_; }

  // Height of the swing sole origin above the stance sole [m] (the plant's kinematics).
  double swing_height(int side, const Arr & x_in) { return height(side, load(x_in)); }

  double height(int side, const State & x) {
    double pose[3];
    self().plant_swing_pose(side, x, pose);
    return pose[1];
  }

  // Swing sole (x, z, pitch) relative to the stance sole (the plant's kinematics).
  py::tuple swing_pose_at(int side, const Arr & x_in) {
    double pose[3];
    self().plant_swing_pose(side, load(x_in), pose);
    return py::make_tuple(pose[0], pose[1], pose[2]);
  }

  // g = J_t^T F (9 values, root rows first) of the force now set, at x with `side` standing.
  Eigen::VectorXd generalized_force(int side, const Arr & x_in) {
    const State x = load(x_in);
    return self().plant(side).torso_force(x.data(), force_);
  }

  // h in [0, h_max] where the RK4 step of length h from x (the law at every stage, or (tau, sddot) held)
  // puts the swing sole at z = 0 (`simulate.Run.locate_touchdown`): 0 if it is there already, h_max if
  // the step's end is still above it (the grid's z <= 0 and this re-integration differ in round-off),
  // Brent's root in between otherwise. Counts the RK4 steps it takes into `steps`.
  double locate_touchdown(int side, const State & x, double h_max, int mode, const Vec6 & tau, double sddot,
                          int & steps) {
    if (self().height(side, x) <= 0.0) return 0.0;
    auto height = [&](double h) {
      Sample sample;
      State end;
      sample_and_step(side, x, h, mode, &tau, sddot, sample, end.data());
      return self().height(side, end);
    };
    ++steps;
    if (height(h_max) > 0.0) return h_max;
    return brent_root(height, 0.0, h_max, TOUCHDOWN_XTOL, TOUCHDOWN_RTOL, TOUCHDOWN_MAX_ITER, steps);
  }

  // `locate_touchdown` for Python: (h, the RK4 steps it took).
  py::tuple locate_touchdown_py(int side, const Arr & x_in, double h_max, int mode, const std::optional<Arr> & hold_tau,
                                double hold_sddot) {
    const Vec6 hold = held(mode, hold_tau);
    const State x = load(x_in);
    if (mode == CONTROL_AND_HOLD) throw std::invalid_argument("the touchdown search holds the step's command or runs the law");
    int steps = 0;
    double h;
    {
      py::gil_scoped_release release;
      h = locate_touchdown(check_side(side), x, h_max, mode, hold, hold_sddot, steps);
    }
    return py::make_tuple(h, steps);
  }

  // A constant force F = (F_x, F_z) [N] on the torso CoM in the plant's dynamics from now on (both
  // sides; (0, 0) removes it): it adds J_t^T F to the plant's generalized forces and the ground's
  // reaction loses its root rows.
  void set_force(double fx, double fz) {
    if (!std::isfinite(fx) || !std::isfinite(fz)) throw std::invalid_argument("a force must be finite");
    force_[0] = fx;
    force_[1] = fz;
    forced_ = fx != 0.0 || fz != 0.0;
  }

  py::tuple force() const { return py::make_tuple(force_[0], force_[1]); }

  // The grid sample at x, then the RK4 step of length h from it into `out`; whether it is finite.
  bool sample_and_step(int side, const State & x, double h, int mode, const Vec6 * hold_tau, double hold_sddot,
                       Sample & sample, double * out) {
    side = check_side(side);
    State k1;
    self().grid_sample(side, x, mode, hold_tau, hold_sddot, sample, k1);
    return rk4(side, x, h, k1, mode == CONTINUOUS ? CONTINUOUS : HOLD, sample.tau, sample.sddot, out);
  }

  // x_new = x + h/6 (k1 + 2 (k2 + k3) + k4); the law at every stage (CONTINUOUS) or (tau, sddot) held.
  bool rk4(int side, const State & x, double h, const State & k1, int mode, const Vec6 & tau_hold,
           double sddot_hold, double * out) {
    const bool control = mode == CONTINUOUS;
    State xs, k2, k3, k4;
    Vec6 tau = tau_hold;
    double sddot = sddot_hold;
    for (int i = 0; i < NX; ++i) xs[i] = x[i] + 0.5 * h * k1[i];
    self().derivative(side, xs, control, tau, sddot, k2);
    for (int i = 0; i < NX; ++i) xs[i] = x[i] + 0.5 * h * k2[i];
    if (!control) tau = tau_hold;
    self().derivative(side, xs, control, tau, sddot, k3);
    for (int i = 0; i < NX; ++i) xs[i] = x[i] + h * k3[i];
    if (!control) tau = tau_hold;
    self().derivative(side, xs, control, tau, sddot, k4);
    bool finite = true;
    const double c = h / 6.0;
    for (int i = 0; i < NX; ++i) {
      out[i] = x[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
      if (!std::isfinite(out[i])) finite = false;
    }
    return finite;
  }

 protected:
  bool shared_;
  std::array<Vec6, 2> limits_;
  double force_[2] = {0.0, 0.0};
  bool forced_ = false;

  Derived & self() { return static_cast<Derived &>(*this); }

  // tau clipped to the side's limit, in place; whether anything was clipped.
  bool clip(int side, Vec6 & tau) const {
    const Vec6 & lim = limits_[side];
    const Vec6 clipped = tau.cwiseMin(lim).cwiseMax(-lim);
    const bool saturated = (clipped.array() != tau.array()).any();
    tau = clipped;
    return saturated;
  }

  static int check_side(int side) {
    if (side != 0 && side != 1) throw std::out_of_range("side must be 0 (left) or 1 (right)");
    return side;
  }

  static State load(const Arr & x_in) {
    if (x_in.ndim() != 1 || x_in.shape(0) != NX) throw std::invalid_argument("the native state must have 20 values");
    State x;
    std::copy(x_in.data(), x_in.data() + NX, x.begin());
    return x;
  }
};

class Stepper : public StepperBase<Stepper> {
  friend class StepperBase<Stepper>;

 public:
  Stepper(std::shared_ptr<Law> left, std::shared_ptr<Law> right, const Model & left_floating,
          const Model & left_welded, int left_sole_f, int left_sole_w, int left_torso_f, int left_base_f,
          const Model & right_floating, const Model & right_welded, int right_sole_f, int right_sole_w,
          int right_torso_f, int right_base_f, bool shared)
      : StepperBase(shared),
        laws_{std::move(left), std::move(right)},
        plants_{Plant(left_floating, left_welded, left_sole_f, left_sole_w, left_torso_f, left_base_f),
                Plant(right_floating, right_welded, right_sole_f, right_sole_w, right_torso_f, right_base_f)} {}

  // Mean cost [µs] of each Pinocchio call of a step made from C++ at x, over n calls: the floor of
  // this route (no Python between the calls).
  py::dict time_calls(int side, const Arr & x_in, int n) {
    const State x = load(x_in);
    Law & law = *laws_.at(check_side(side));
    Plant & p = plant(side);
    p.load(x.data());
    Vec6 tau = Vec6::Zero();
    for (int i = 0; i < NJ; ++i) {
      law.q9[3 + i] = x[Y0 + i];
      law.v9[3 + i] = x[DY0 + i];
      p.tau[i] = 0.0;
    }
    auto time = [n](auto && fn) {
      for (int k = 0; k < n / 10 + 1; ++k) fn();
      const auto t0 = std::chrono::steady_clock::now();
      for (int k = 0; k < n; ++k) fn();
      return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / n;
    };
    py::dict out;
    out["crba"] = time([&] { zmp_stepper::crba(law.model, law.data, law.q9); });
    out["nonlinear_effects"] = time([&] { zmp_stepper::nonlinear_effects(law.model, law.data, law.q9, law.v9); });
    out["aba"] = time([&] { zmp_stepper::aba(p.welded, p.wdata, p.y, p.dy, p.tau); });
    Vec6 ddy;
    double wrench[3];
    out["cholesky_solve"] = time([&] { solve_from_terms(law.data.M, law.data.nle, tau, ddy, wrench); });
    out["frame_placement"] = time([&] {
      double pose[3];
      swing_pose(law.model, law.data, p.sole_floating, pose);
    });
    double sink[NJ];
    out["control_law"] = time([&] { law.command(x.data(), sink); });
    return out;
  }

  // Whether the plant takes the law's commanded yddot as its own where that is exact (`cancels`).
  bool exact_cancellation = true;

 private:
  std::array<std::shared_ptr<Law>, 2> laws_;
  std::array<Plant, 2> plants_;

  // The plant's yddot is the law's commanded one, to round-off, when it shares the law's M_f, h_f at
  // this state and receives tau_y = M_y yddot_c + h_y as the law computed it (no torque clipped, no
  // force on the torso): M_y^-1 (tau_y - h_y) = yddot_c, so the Cholesky solve is skipped there.
  bool cancels(bool saturated) const { return exact_cancellation && !forced_ && !saturated; }

  Law & law(int side) { return *laws_[check_side(side)]; }

  // The swing sole's pose on the welded model's kinematics.
  void plant_swing_pose(int side, const State & x, double * pose) {
    Plant & p = plant(side);
    p.load(x.data());
    zmp_stepper::forward_kinematics(p.welded, p.wdata, p.y);
    swing_pose(p.welded, p.wdata, p.sole_welded, pose);
  }

  Plant & plant(int side) { return plants_[check_side(side)]; }

  // xdot at x with (tau, sddot) from the law (`control`) or as given; the plant's yddot, when plant and
  // controller share one model and the law was just evaluated at x, the law's command where that is
  // exact (`cancels`) and a Cholesky solve on the law's M_f, h_f otherwise, by ABA on the welded model
  // when the command is held or the models differ.
  // A force on the torso (`set_force`) adds g_y = (J_t^T F)_y to what the plant's joints receive.
  void derivative(int side, const State & x, bool control, Vec6 & tau, double & sddot, State & k) {
    Vec6 ddy;
    Plant & p = plant(side);
    if (control) {
      Law & law = *laws_[check_side(side)];
      sddot = law.command(x.data(), tau.data());
      const bool saturated = clip(side, tau);
      if (shared_) {
        if (cancels(saturated))
          ddy = law.ddy;
        else
          solve_from_terms(law.data.M, law.data.nle,
                           forced_ ? Vec6(tau + p.torso_force(x.data(), force_).tail<NJ>()) : tau, ddy, nullptr);
        fill(x, ddy, sddot, k);
        return;
      }
    }
    p.load(x.data());
    p.tau = tau;
    if (forced_) p.tau += p.torso_force(x.data(), force_).tail<NJ>();
    ddy = zmp_stepper::aba(p.welded, p.wdata, p.y, p.dy, p.tau);
    fill(x, ddy, sddot, k);
  }

  static void fill(const State & x, const Vec6 & ddy, double sddot, State & k) {
    k.fill(0.0);
    for (int j = 0; j < NJ; ++j) {
      k[Y0 + j] = x[DY0 + j];
      k[DY0 + j] = ddy[j];
    }
    k[S_IDX] = x[DS_IDX];
    k[DS_IDX] = sddot;
  }

  // The sample's xdot (k1), command, ground wrench and swing sole, all from one crba and one
  // nonLinearEffects on the stance sole's floating model: the law's when it was evaluated here and
  // the plant shares its model, the plant's own otherwise.
  void grid_sample(int side, const State & x, int mode, const Vec6 * hold_tau, double hold_sddot, Sample & out,
                   State & k1) {
    Law & law = *laws_[check_side(side)];
    Plant & p = plant(side);
    const bool control = mode != HOLD;
    if (control) {
      out.sddot = law.command(x.data(), out.tau.data());
    } else {
      out.tau = *hold_tau;
      out.sddot = hold_sddot;
    }
    out.saturated = clip(side, out.tau);
    Vec6 ddy, applied = out.tau;  // what moves the joints: the actuators' tau, and a force's g_y
    if (forced_) applied += p.torso_force(x.data(), force_).tail<NJ>();
    if (control && shared_) {
      // only under the continuous law: a control instant's sample stays the plant's solve, bit for bit
      // what the same command gives when measured and held (`Run.measure`)
      if (mode == CONTINUOUS && cancels(out.saturated)) {
        ddy = law.ddy;
        ground_wrench(law.data.M, law.data.nle, ddy, out.wrench);
      } else {
        solve_from_terms(law.data.M, law.data.nle, applied, ddy, out.wrench);
      }
      swing_pose(law.model, law.data, p.sole_floating, out.pose);
      swing_pose(law.model, law.data, p.base_floating, out.base);
    } else {
      for (int i = 0; i < NJ; ++i) {
        p.q9[3 + i] = x[Y0 + i];
        p.v9[3 + i] = x[DY0 + i];
      }
      zmp_stepper::crba(p.floating, p.fdata, p.q9);
      zmp_stepper::nonlinear_effects(p.floating, p.fdata, p.q9, p.v9);
      solve_from_terms(p.fdata.M, p.fdata.nle, applied, ddy, out.wrench);
      swing_pose(p.floating, p.fdata, p.sole_floating, out.pose);
      swing_pose(p.floating, p.fdata, p.base_floating, out.base);
    }
    if (forced_)  // the root rows: M_f[:3] a + h_f[:3] = lambda + g[:3]
      for (int r = 0; r < 3; ++r) out.wrench[r] -= p.g[r];
    fill(x, ddy, out.sddot, k1);
  }

};

// The plant of one stance side in the rotation phase: the floating model rooted at the stance toe
// edge (`model.ToeModel`), whose root translation is held at the toe and whose root pitch is the foot's.
struct ToePlant {
  Model floating;
  Data fdata, jdata;
  pin::FrameIndex sole, torso, base;
  Eigen::VectorXd q9, v9;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J;
  Eigen::Matrix<double, 9, 1> g;  // J_t^T F on the toe model: root rows (x, z, pitch), then y's

  ToePlant(const Model & f, int sole_, int torso_, int base_)
      : floating(f), fdata(f), jdata(f), sole(static_cast<pin::FrameIndex>(sole_)),
        torso(static_cast<pin::FrameIndex>(torso_)), base(static_cast<pin::FrameIndex>(base_)), q9(Eigen::VectorXd::Zero(9)), v9(Eigen::VectorXd::Zero(9)),
        J(6, 9), g(Eigen::Matrix<double, 9, 1>::Zero()) {
    if (floating.nv != 9) throw ModelError("the toe model must have nv = 9");
    if (sole >= floating.frames.size() || torso >= floating.frames.size() || base >= floating.frames.size())
      throw ModelError("swing sole, torso or base frame index out of range");
  }

  // q9 = (0, 0, theta, y), v9 = (0, 0, thetadot, ydot) from the native state.
  void load(const double * x) {
    for (int i = 0; i < 7; ++i) {
      q9[2 + i] = x[2 + i];
      v9[2 + i] = x[11 + i];
    }
  }

  const Eigen::Matrix<double, 9, 1> & torso_force(const double * x, const double * force) {
    load(x);
    zmp_stepper::frame_jacobian(floating, jdata, q9, torso, J);
    g = J.row(0).transpose() * force[0] + J.row(2).transpose() * force[1];
    return g;
  }
};

// The rotation phase's closed loop (`simulate.NativeRotationIntegrator`): the laws of `RotationLaw` on
// the plant's toe models, in the native layout with the foot's pitch theta at x[2] and its rate at x[11].
// The plant's dynamics are M_f[2:, 2:] Qddot + h_f[2:] = (0, tau_y) + g[2:] (Cholesky), the toe
// reaction (R_x, R_z) = M_f[:2, 2:] Qddot + h_f[:2] - g[:2], reported as a wrench at the flat stance
// sole's origin with M_y = -toe_x R_z (the ZMP at the toe); the swing sole relative to that origin.
//
// With L = Law (`EarlyRotationStepper`) the flat phase's law drives the plant on its toe: the foot turned
// before s_r, where the plant's ZMP reached the toe under the flat-foot law; the law's terms are then its
// flat-foot model's, never the plant's (`shared` must be false).
template <typename L>
class ToeStepper : public StepperBase<ToeStepper<L>> {
  friend class StepperBase<ToeStepper<L>>;
  using Base = StepperBase<ToeStepper<L>>;
  using Base::check_side;
  using Base::clip;
  using Base::force_;
  using Base::forced_;
  using Base::shared_;

 public:
  ToeStepper(std::shared_ptr<L> left, std::shared_ptr<L> right, const Model & left_floating, int left_sole,
             int left_torso, int left_base, const Model & right_floating, int right_sole, int right_torso,
             int right_base, bool shared, double toe_x)
      : Base(shared),
        laws_{std::move(left), std::move(right)},
        plants_{ToePlant(left_floating, left_sole, left_torso, left_base),
                ToePlant(right_floating, right_sole, right_torso, right_base)},
        toe_x_(toe_x) {
    if (std::is_same_v<L, Law> && shared) throw ModelError("the flat-foot law's terms are not the toe model's");
  }

 private:
  using Mat7 = Eigen::Matrix<double, 7, 7>;
  using Vec7 = Eigen::Matrix<double, 7, 1>;
  std::array<std::shared_ptr<L>, 2> laws_;
  std::array<ToePlant, 2> plants_;
  double toe_x_;

  L & law(int side) { return *laws_[check_side(side)]; }
  ToePlant & plant(int side) { return plants_[check_side(side)]; }

  // The swing sole's pose, and the base's if `base` is given, relative to the flat sole's origin.
  void plant_swing_pose(int side, const State & x, double * pose, double * base = nullptr) {
    ToePlant & p = plants_[check_side(side)];
    p.load(x.data());
    zmp_stepper::forward_kinematics(p.floating, p.fdata, p.q9);
    swing_pose(p.floating, p.fdata, p.sole, pose);
    pose[0] += toe_x_;
    if (base != nullptr) {
      swing_pose(p.floating, p.fdata, p.base, base);
      base[0] += toe_x_;
    }
  }

  // Qddot (and the toe reaction into `reaction` if given) from M_f (upper triangle) and h_f at a state:
  // M_f[2:, 2:] Qddot = (0, tau + g_y) + g_theta - h_f[2:].
  void solve(const Eigen::MatrixXd & Mf, const Eigen::VectorXd & hf, const Vec6 & tau, const double * g,
             Vec7 & ddQ, double * reaction) const {
    const Mat7 M7 = Mf.bottomRightCorner<7, 7>().selfadjointView<Eigen::Upper>();
    Vec7 rhs;
    rhs[0] = -hf[2];
    for (int i = 0; i < NJ; ++i) rhs[1 + i] = tau[i] - hf[3 + i];
    if (g != nullptr)
      for (int i = 0; i < 7; ++i) rhs[i] += g[2 + i];
    ddQ = Eigen::LLT<Mat7>(M7).solve(rhs);
    if (reaction != nullptr) {
      for (int r = 0; r < 2; ++r) reaction[r] = Mf.block<1, 7>(r, 2).dot(ddQ) + hf[r] - (g != nullptr ? g[r] : 0.0);
      reaction[2] = -toe_x_ * reaction[1];
    }
  }

  static void fill(const State & x, const Vec7 & ddQ, double sddot, State & k) {
    k.fill(0.0);
    for (int j = 0; j < 7; ++j) {
      k[2 + j] = x[11 + j];
      k[11 + j] = ddQ[j];
    }
    k[S_IDX] = x[DS_IDX];
    k[DS_IDX] = sddot;
  }

  // The plant's terms at x: the law's when it was just evaluated there and the models are the same,
  // the plant's own crba and nonLinearEffects otherwise.
  std::pair<const Eigen::MatrixXd *, const Eigen::VectorXd *> terms(int side, const State & x, bool control) {
    if (control && shared_) {
      const L & law = *laws_[side];
      return {&law.data.M, &law.data.nle};
    }
    ToePlant & p = plants_[side];
    p.load(x.data());
    zmp_stepper::crba(p.floating, p.fdata, p.q9);
    zmp_stepper::nonlinear_effects(p.floating, p.fdata, p.q9, p.v9);
    return {&p.fdata.M, &p.fdata.nle};
  }

  void derivative(int side, const State & x, bool control, Vec6 & tau, double & sddot, State & k) {
    if (control) {
      sddot = laws_[side]->command(x.data(), tau.data());
      clip(side, tau);
    }
    const double * g = forced_ ? plants_[side].torso_force(x.data(), force_).data() : nullptr;
    const auto [Mf, hf] = terms(side, x, control);
    Vec7 ddQ;
    solve(*Mf, *hf, tau, g, ddQ, nullptr);
    fill(x, ddQ, sddot, k);
  }

  void grid_sample(int side, const State & x, int mode, const Vec6 * hold_tau, double hold_sddot, Sample & out,
                   State & k1) {
    check_side(side);
    const bool control = mode != HOLD;
    if (control) {
      out.sddot = laws_[side]->command(x.data(), out.tau.data());
    } else {
      out.tau = *hold_tau;
      out.sddot = hold_sddot;
    }
    out.saturated = clip(side, out.tau);
    const double * g = forced_ ? plants_[side].torso_force(x.data(), force_).data() : nullptr;
    const auto [Mf, hf] = terms(side, x, control);
    Vec7 ddQ;
    solve(*Mf, *hf, out.tau, g, ddQ, out.wrench);
    fill(x, ddQ, out.sddot, k1);
    plant_swing_pose(side, x, out.pose, out.base);
  }
};

using RotationStepper = ToeStepper<RotationLaw>;
using EarlyRotationStepper = ToeStepper<Law>;

// The single-support loop of `simulate.Run` over grid samples, natively (`Loop.run`): each grid sample
// and its RK4 step, then what the Python loop does with a sample that needs nothing of Python (the ZMP
// and friction ratio, the step's statistics, `sample_passes`, the heel check of the rotation phase, the
// grazing test, the log row, arming the touchdown, the measurement under noise and delay), with the
// same arithmetic in the same order, until a sample that Python must handle itself. The loop stops
// BEFORE a sample (a force's edge at it or inside its grid step; a measured control instant whose
// command is singular, or that Python measures itself, or whose noise draws ran out) or AT one, with
// nothing of that sample kept (the swing sole at the ground once armed where the loop cannot locate
// it, a failing check, a grazing candidate, eq. 28 singular, a non-finite step, s crossing the next
// push's s or s_r): Python then runs that sample as it runs every
// sample, re-computing it, so that every walk is the per-sample loop's to the bit. At the touchdown
// (the swing sole at the ground once armed, the foot unable to start turning) the loop also locates it
// in the grid step before, as `Run.touchdown` does (`locate_touchdown`, the step to it, the sample
// there), logs that sample and stops there (STOP_TOUCHDOWN): Python keeps its checks and the impact.
// The rows go into the run's own table (`simulate.LogRecorder`); where it has no room for the next
// sample's row and a touchdown's, the loop stops before that sample (STOP_FULL) for Python to grow it.
enum Stop : int { STOP_BEFORE = 1, STOP_AT = 2, STOP_TOUCHDOWN = 3, STOP_FULL = 4 };

// A force's start or end this close to a grid sample acts at the sample [s] (`simulate.EDGE_TOL`).
constexpr double EDGE_TOL = 1e-12;
// A log row (`simulate.LogRecorder`): q, qdot (role order), s, sdot, tau (role order), the swing sole's
// world x, z and pitch, t, the ZMP, l_d, F_x, F_z, the stance foot's pitch, then the floating
// configuration q_f: the base's world x, z and pitch and the joints in the floating model's order.
constexpr int LOG_WIDTH = 38;
// the first column of q_f in a log row
constexpr int LOG_QF = 29;

// A grid step of the loop as `simulate.Piece` keeps it: its start state, the command it held, its time.
struct Piece {
  State x;
  bool has_hold = false;
  Vec6 hold_tau = Vec6::Zero();
  double hold_sddot = 0.0;
  double t = 0.0;
};

struct Loop {
  // the run's constants (`simulate.ContactMonitor`, `SimulationSettings`, l_d of the gait)
  double dt = 1e-3, heel_x = 0.0, toe_x = 0.0, mu = 1.0, scuff = 0.0, max_step_time = 0.0, s_high = 0.0;
  double lift_height = 0.0, graze_band = 0.0, zmp_start = 0.0, zmp_slope = 0.0;
  double zmp_s_max = std::numeric_limits<double>::infinity();
  int n_hold = 0, log_every = 1;  // n_hold 0: the continuous law
  bool measures = false;
  // this call's step and its events
  double t_start = 0.0, stance_x = 0.0;
  double next_edge = std::numeric_limits<double>::infinity();
  double push_s = std::numeric_limits<double>::infinity(), s_r = std::numeric_limits<double>::infinity();
  bool rotating = false;  // the rotation phase's law (s_r is behind)
  bool pivot = false;     // the plant on its toe (the rotation phase, or the foot turned before s_r)
  bool tippable = false;  // the foot may still start turning where the ZMP passes the toe (`Run.tip`)
  // the Python loop's state, carried in and out
  long k = 0;
  bool armed = false;
  double low_1 = -std::numeric_limits<double>::infinity(), low_2 = -std::numeric_limits<double>::infinity();
  bool has_hold = false;
  Vec6 hold_tau = Vec6::Zero();
  double hold_sddot = 0.0;
  // `ContactMonitor`'s statistics
  double max_zmp_error = 0.0, min_normal_force = std::numeric_limits<double>::infinity();
  double max_friction_ratio = 0.0, max_abs_torque = 0.0, max_foot_pitch = 0.0;
  long saturated = 0;
  // what the last call ran: its samples, its last two grid steps (newest first)
  long processed = 0;
  std::array<Piece, 2> last;
  // the log's table (`run_loop` sets it for the call): `capacity` rows of LOG_WIDTH, `rows` of them used
  double * table = nullptr;
  long capacity = 0, rows = 0;
  // role order from native order (`model.StanceModel.from_native`): q[i] = sign[i] y[order[i]]
  std::array<int, NJ> order{-1, -1, -1, -1, -1, -1};
  std::array<double, NJ> sign{};
  // per stance side, the index in q_f of each role-ordered joint (`model.Biped.joint_indices`)
  std::array<std::array<int, NJ>, 2> floating{};
  bool has_floating = false;
  // `Run.measure` at control instants when `measures`: the noise's standard deviations and its draws
  // for the next instants (12 per instant, q's 6 then qdot's, role order; `noisy` false: no noise),
  // those used so far, the delay in periods and the step's last measurements (oldest first)
  bool measures_here = true;  // false: every measured instant is Python's (a tool watches `Run.measure`)
  bool noisy = false;
  double q_std = 0.0, dq_std = 0.0;
  std::vector<double> noise;
  long noise_used = 0;
  int delay_periods = 0;
  std::vector<State> measured;
  // at STOP_TOUCHDOWN: the step's length to the touchdown in the last grid step, the state and sample
  // there, and the RK4 steps the search took
  double touchdown_h = 0.0;
  State touchdown_x{};
  Sample touchdown_sample;
  int touchdown_steps = 0;

  // Samples from x at sample k until one that Python handles; x is left at that sample.
  template <typename S>
  int run(S & stepper, int side, State & x) {
    constexpr double nan = std::numeric_limits<double>::quiet_NaN();
    constexpr double inf = std::numeric_limits<double>::infinity();
    processed = 0;
    for (;;) {
      if (rows + 2 > capacity) return STOP_FULL;  // this sample's row and a touchdown's
      const double t = t_start + static_cast<double>(k) * dt;
      // `Run.single_support`: a force's edge at or inside this grid step is Python's (apply_force, pieces)
      if (next_edge <= t + EDGE_TOL || !(next_edge >= t + dt - EDGE_TOL)) return STOP_BEFORE;
      const bool control_now = n_hold > 0 && k % n_hold == 0;
      const bool measuring = control_now && measures;
      // a measured instant's command, kept with its measurement only if the sample is the loop's
      Vec6 tau_now = hold_tau;
      double sddot_now = hold_sddot;
      if (measuring) {
        if (!measures_here) return STOP_BEFORE;
        if (noisy && 12 * (noise_used + 1) > static_cast<long>(noise.size())) return STOP_BEFORE;  // draw more
        measure(x);
        try {
          sddot_now = stepper.command(side, candidate, tau_now);
        } catch (const Singular &) {
          return STOP_BEFORE;  // Python's own instant raises it again, with the law's diagnostics
        }
      }
      const int mode = measuring ? HOLD : (control_now ? CONTROL_AND_HOLD : (has_hold ? HOLD : CONTINUOUS));
      Sample out;
      State x_next;
      bool finite;
      try {
        finite = stepper.sample_and_step(side, x, dt, mode, &tau_now, sddot_now, out, x_next.data());
      } catch (const Singular &) {
        return STOP_AT;  // Python's own call raises it again, with the law's diagnostics
      }
      const double z = out.pose[1], pitch = out.pose[2];
      if (armed && z <= 0.0) {  // the touchdown, in the grid step before this sample
        // Python's: a grid step it ran (the pieces are its), or a foot that may turn first (`Run.tip`)
        if (processed == 0 || tippable) return STOP_AT;
        const int stop = locate(stepper, side);
        if (stop == STOP_TOUCHDOWN && measuring) {  // Python measures this sample too, then finds it landed
          std::swap(measured, ring);
          if (noisy) ++noise_used;
        }
        return stop;
      }
      const double s = x[S_IDX], ds = x[DS_IDX];
      const double l_d = zmp_start + zmp_slope * std::min(s, zmp_s_max);
      const double r_x = out.wrench[0], r_z = out.wrench[1], m_y = out.wrench[2];
      // `zmp_and_friction`; the rotation phase's ZMP is the toe (`ContactMonitor.observe`)
      double zmp = r_z != 0.0 ? -m_y / r_z : nan;
      const double ratio = r_z > 0.0 ? std::fabs(r_x) / r_z : inf;
      if (pivot) zmp = toe_x;
      // `heel_toe_heights` and the lower of the two (Python's min keeps the first of equals)
      const double sn = std::sin(pitch);
      const double heel_z = z - sn * heel_x, toe_z = z - sn * toe_x;
      const double low = toe_z < heel_z ? toe_z : heel_z;
      // `sample_passes`, comparison for comparison (NaN fails it)
      const bool passes = r_z > 0.0 && heel_x <= zmp && zmp <= toe_x && ratio <= mu && ds > 0.0 && low >= -scuff
                          && t - t_start <= max_step_time && s <= s_high;
      if (!passes) return STOP_AT;
      double theta = 0.0;
      if (pivot) {  // `ContactMonitor.check_heel`
        theta = x[2];
        if ((toe_x - heel_x) * std::sin(theta) < -scuff) return STOP_AT;
      }
      if (low_1 < low_2 && low_1 <= low && 2.0 * low_1 - (low > low_2 ? low : low_2) < graze_band) return STOP_AT;
      if (!finite) return STOP_AT;
      if (x_next[S_IDX] >= push_s) return STOP_AT;
      if (!rotating && x_next[S_IDX] >= s_r) return STOP_AT;
      // the sample is the loop's: keep it as `Run.single_support` does
      if (measuring) {
        has_hold = true;
        hold_tau = tau_now;
        hold_sddot = sddot_now;
        std::swap(measured, ring);
        if (noisy) ++noise_used;
      } else if (control_now) {
        has_hold = true;
        hold_tau = out.tau;
        hold_sddot = out.sddot;
      }
      const double tau_max = out.tau.cwiseAbs().maxCoeff();
      if (tau_max > max_abs_torque) max_abs_torque = tau_max;
      if (out.saturated) ++saturated;
      const double err = std::fabs(zmp - l_d);
      if (err > max_zmp_error) max_zmp_error = err;
      if (r_z < min_normal_force) min_normal_force = r_z;
      if (ratio > max_friction_ratio) max_friction_ratio = ratio;
      if (pivot && theta > max_foot_pitch) max_foot_pitch = theta;
      low_2 = low_1;
      low_1 = low;
      if (k % log_every == 0) log_row(side, x, out, t, zmp, l_d);
      // right after an impact (s = 0) the swing foot must first lift; a start mid-step in the air at once
      if (!armed && (z > lift_height || (k == 0 && s > 0.0 && z > 0.0))) armed = true;
      last[1] = last[0];
      last[0] = Piece{x, has_hold, hold_tau, hold_sddot, t};
      x = x_next;
      ++k;
      ++processed;
    }
  }

  // `Run.measure` at x: the joints with this instant's noise (role order, q's draw first), appended to
  // the step's measurements (`ring`, the last delay_periods + 1 of them); the controller's state
  // (`candidate.front()`) is the oldest, with s, sdot (and on the toe the foot's pitch and rate) exact.
  std::vector<State> ring;
  State candidate{};
  void measure(const State & x) {
    State m{};
    const double * n = noisy ? noise.data() + 12 * noise_used : nullptr;
    for (int i = 0; i < NJ; ++i) {
      double q = sign[i] * x[Y0 + order[i]], dq = sign[i] * x[DY0 + order[i]];
      if (n != nullptr) {
        q = q + q_std * n[i];
        dq = dq + dq_std * n[6 + i];
      }
      m[Y0 + order[i]] = sign[i] * q;
      m[DY0 + order[i]] = sign[i] * dq;
    }
    ring = measured;
    ring.push_back(m);
    if (static_cast<int>(ring.size()) > delay_periods + 1) ring.erase(ring.begin());
    State used = ring.front();
    used[S_IDX] = x[S_IDX];
    used[DS_IDX] = x[DS_IDX];
    if (pivot) {
      used[2] = x[2];
      used[11] = x[11];
    }
    candidate = used;
  }

  void log_row(int side, const State & x, const Sample & out, double t, double zmp, double l_d) {
    double * r = table + rows * LOG_WIDTH;
    ++rows;
    for (int i = 0; i < NJ; ++i) {
      r[i] = sign[i] * x[Y0 + order[i]];
      r[6 + i] = sign[i] * x[DY0 + order[i]];
      r[14 + i] = sign[i] * out.tau[order[i]];
      r[LOG_QF + floating[side][i]] = r[i];
    }
    r[12] = x[S_IDX];
    r[13] = x[DS_IDX];
    const double rest[] = {out.pose[0] + stance_x, out.pose[1], out.pose[2], t, zmp, l_d, out.wrench[0], out.wrench[1],
                           x[2], out.base[0] + stance_x, out.base[1], out.base[2]};
    std::copy(std::begin(rest), std::end(rest), r + 20);
  }

  // Per stance side (left, right), the q_f index of each role-ordered joint, for the log rows' q_f.
  void set_floating(const std::vector<int> & left, const std::vector<int> & right) {
    const std::vector<int> * sides[] = {&left, &right};
    for (int side = 0; side < 2; ++side) {
      const std::vector<int> & idx = *sides[side];
      if (idx.size() != NJ) throw std::invalid_argument("a side's joint indices have 6 entries");
      std::array<bool, NJ> seen{};
      for (int i = 0; i < NJ; ++i) {
        const int col = idx[i] - 3;
        if (col < 0 || col >= NJ || seen[col]) throw std::invalid_argument("joint indices are a permutation of 3..8");
        seen[col] = true;
        floating[side][i] = idx[i];
      }
    }
    has_floating = true;
  }

  // Role order from native order (`model.StanceModel.ORDER`, `SIGN`), for the log rows.
  void set_roles(const std::vector<int> & order_in, const std::vector<double> & sign_in) {
    if (order_in.size() != NJ || sign_in.size() != NJ) throw std::invalid_argument("the role map has 6 entries");
    std::array<bool, NJ> seen{};
    for (int i = 0; i < NJ; ++i) {
      if (order_in[i] < 0 || order_in[i] >= NJ || seen[order_in[i]]) throw std::invalid_argument("order is not a permutation of 0..5");
      if (sign_in[i] != 1.0 && sign_in[i] != -1.0) throw std::invalid_argument("a sign is 1 or -1");
      seen[order_in[i]] = true;
      order[i] = order_in[i];
      sign[i] = sign_in[i];
    }
  }

  // `Run.touchdown`'s search in the last grid step (`last[0]`, under its command), the sample at the
  // touchdown and its log row (`Run.touchdown` logs it whatever `log_every`).
  template <typename S>
  int locate(S & stepper, int side) {
    const Piece & before = last[0];
    const int mode = before.has_hold ? HOLD : CONTINUOUS;
    touchdown_steps = 0;
    try {
      touchdown_h = stepper.locate_touchdown(side, before.x, dt, mode, before.hold_tau, before.hold_sddot,
                                             touchdown_steps);
      touchdown_x = before.x;
      if (touchdown_h > 0.0) {
        Sample sample;
        stepper.sample_and_step(side, before.x, touchdown_h, mode, &before.hold_tau, before.hold_sddot, sample,
                                touchdown_x.data());
        ++touchdown_steps;
      }
      stepper.sample_at(side, touchdown_x, mode, &before.hold_tau, before.hold_sddot, touchdown_sample);
    } catch (const Singular &) {
      return STOP_AT;  // Python's search raises it again, with the law's diagnostics
    }
    const Sample & out = touchdown_sample;
    const double r_z = out.wrench[1];
    const double zmp = pivot ? toe_x : (r_z != 0.0 ? -out.wrench[2] / r_z : std::numeric_limits<double>::quiet_NaN());
    const double l_d = zmp_start + zmp_slope * std::min(touchdown_x[S_IDX], zmp_s_max);
    log_row(side, touchdown_x, out, before.t + touchdown_h, zmp, l_d);
    return STOP_TOUCHDOWN;
  }
};

Arr state_array(const State & x) {
  Arr out(NX);
  std::copy(x.begin(), x.end(), out.mutable_data());
  return out;
}

// `Loop.run` for Python: the loop without the GIL, its log rows written into `table` from row
// `loop.rows` on (a C-contiguous float64 array of LOG_WIDTH columns, which the caller keeps), then
// (stop, x at the stopping sample, the last grid steps as `simulate.Piece`s, oldest first, and at
// STOP_TOUCHDOWN (h, the state and the sample at the touchdown, the search's RK4 steps), None otherwise).
template <typename S>
py::tuple run_loop(Loop & loop, S & stepper, int side, const Arr & x_in, py::array & table) {
  if (x_in.ndim() != 1 || x_in.shape(0) != NX) throw std::invalid_argument("the native state must have 20 values");
  if (side != 0 && side != 1) throw std::out_of_range("side must be 0 (left) or 1 (right)");
  if (!(loop.dt > 0.0) || loop.log_every < 1 || loop.n_hold < 0)
    throw std::invalid_argument("the loop needs dt > 0, log_every >= 1 and n_hold >= 0");
  if (loop.order[0] < 0 || !loop.has_floating)
    throw std::invalid_argument("the loop's role maps are not set (set_roles, set_floating)");
  if (!table.dtype().is(py::dtype::of<double>()) || table.ndim() != 2 || table.shape(1) != LOG_WIDTH
      || !(table.flags() & py::array::c_style) || !table.writeable())
    throw std::invalid_argument("the log table must be a writeable C-contiguous float64 array of "
                                + std::to_string(LOG_WIDTH) + " columns");
  if (loop.rows < 0 || loop.rows > table.shape(0))
    throw std::out_of_range("the loop's row " + std::to_string(loop.rows) + " lies outside the log table");
  // the table is the caller's for this call only: the pointer goes whichever way the call ends
  struct Lend {
    Loop & loop;
    Lend(Loop & l, py::array & t) : loop(l) {
      loop.table = static_cast<double *>(t.mutable_data());
      loop.capacity = static_cast<long>(t.shape(0));
    }
    ~Lend() {
      loop.table = nullptr;
      loop.capacity = 0;
    }
  } lend(loop, table);
  State x;
  std::copy(x_in.data(), x_in.data() + NX, x.begin());
  int stop;
  {
    py::gil_scoped_release release;
    stop = loop.run(stepper, side, x);
  }
  py::list pieces;
  for (long i = std::min<long>(loop.processed, 2) - 1; i >= 0; --i) {
    const Piece & p = loop.last[i];
    py::object hold = py::none();
    if (p.has_hold) hold = py::make_tuple(tau_array(p.hold_tau), p.hold_sddot);
    pieces.append(py::make_tuple(state_array(p.x), hold, p.t, loop.dt));
  }
  py::object located = py::none();
  if (stop == STOP_TOUCHDOWN)
    located = py::make_tuple(loop.touchdown_h, state_array(loop.touchdown_x), sample_result(loop.touchdown_sample),
                             loop.touchdown_steps);
  return py::make_tuple(stop, state_array(x), pieces, located);
}

// (tau_y, sddot) of a law at the native state x, for Python.
template <typename L>
py::tuple law_command(L & law, const Arr & x) {
  if (x.ndim() != 1 || x.shape(0) != NX) throw std::invalid_argument("the native state must have 20 values");
  Arr tau(NJ);
  const double sddot = law.command(x.data(), tau.mutable_data());
  return py::make_tuple(tau, sddot);
}

// The Python class of a `ToeStepper` of law L.
template <typename L>
void bind_toe_stepper(py::module_ & m, const char * name, const char * doc) {
  using T = ToeStepper<L>;
  py::class_<T>(m, name, doc)
      .def(py::init<std::shared_ptr<L>, std::shared_ptr<L>, const Model &, int, int, int, const Model &, int, int,
                    int, bool, double>(),
           py::arg("left").none(false), py::arg("right").none(false), py::arg("left_floating"), py::arg("left_sole"),
           py::arg("left_torso"), py::arg("left_base"), py::arg("right_floating"), py::arg("right_sole"),
           py::arg("right_torso"), py::arg("right_base"), py::arg("shared"), py::arg("toe_x"))
      .def("advance", &T::advance, py::arg("side"), py::arg("x"), py::arg("h"), py::arg("mode"),
           py::arg("hold_tau") = py::none(), py::arg("hold_sddot") = 0.0)
      .def("sample", &T::sample, py::arg("side"), py::arg("x"), py::arg("mode"), py::arg("hold_tau") = py::none(),
           py::arg("hold_sddot") = 0.0)
      .def("swing_height", &T::swing_height, py::arg("side"), py::arg("x"))
      .def("locate_touchdown", &T::locate_touchdown_py, py::arg("side"), py::arg("x"), py::arg("h_max"),
           py::arg("mode"), py::arg("hold_tau") = py::none(), py::arg("hold_sddot") = 0.0,
           "Where the RK4 step of length h <= h_max from x under the mode's command puts the swing sole at z = 0 (`simulate.Run.locate_touchdown`, Brent's method): (h, RK4 steps taken).")
      .def("swing_pose", &T::swing_pose_at, py::arg("side"), py::arg("x"))
      .def("set_torque_limit", &T::set_torque_limit, py::arg("side"), py::arg("limit"))
      .def("set_force", &T::set_force, py::arg("fx"), py::arg("fz"))
      .def_property_readonly("force", &T::force, "The force (F_x, F_z) [N] on the torso CoM now set.")
      .def("generalized_force", &T::generalized_force, py::arg("side"), py::arg("x"))
      .def_property_readonly("shared", &T::shared, "Whether the plant takes the controller's terms.");
}

}  // namespace

PYBIND11_MODULE(_stepper, m) {
  m.doc() = "The native route's hot loop around Pinocchio (see zmp_pathfollow.native).";
  m.attr("STATE_SIZE") = NX;
  m.attr("LOG_WIDTH") = LOG_WIDTH;
  m.attr("STOP_FULL") = static_cast<int>(STOP_FULL);
  m.attr("CONTINUOUS") = static_cast<int>(CONTINUOUS);
  m.attr("HOLD") = static_cast<int>(HOLD);
  m.attr("CONTROL_AND_HOLD") = static_cast<int>(CONTROL_AND_HOLD);
  py::register_exception<Singular>(m, "Singular", PyExc_ArithmeticError);
  py::register_exception<ModelError>(m, "ModelError", PyExc_ValueError);

  py::class_<Model>(m, "Model", "A Pinocchio model rebuilt in this extension from `native.model_spec`.")
      .def(py::init(&build_model), py::arg("joints"), py::arg("frames"), py::arg("armature"), py::arg("gravity"))
      .def_property_readonly("nq", [](const Model & model) { return model.nq; })
      .def_property_readonly("nv", [](const Model & model) { return model.nv; })
      .def("crba", [](const Model & model, const Eigen::VectorXd & q) {
            Data data(model);
            zmp_stepper::crba(model, data, q);
            Eigen::MatrixXd M = data.M;
            M.triangularView<Eigen::StrictlyLower>() = M.transpose().triangularView<Eigen::StrictlyLower>();
            return M;
          })
      .def("nonlinear_effects", [](const Model & model, const Eigen::VectorXd & q, const Eigen::VectorXd & v) {
            Data data(model);
            return Eigen::VectorXd(zmp_stepper::nonlinear_effects(model, data, q, v));
          })
      .def("aba", [](const Model & model, const Eigen::VectorXd & q, const Eigen::VectorXd & v,
                     const Eigen::VectorXd & tau) {
            Data data(model);
            return Eigen::VectorXd(zmp_stepper::aba(model, data, q, v, tau));
          })
      .def("frame_placement", [](const Model & model, const Eigen::VectorXd & q, int frame) {
            if (frame < 0 || frame >= model.nframes) throw std::out_of_range("frame index out of range");
            Data data(model);
            zmp_stepper::forward_kinematics(model, data, q);
            return Eigen::Matrix4d(zmp_stepper::frame_placement(model, data, static_cast<pin::FrameIndex>(frame))
                                       .toHomogeneousMatrix());
          });
  zmp_stepper::bind_impact(m);

  py::class_<Law, std::shared_ptr<Law>>(m, "Law", "Eqs. 17-29 for one stance side (`controller.NativeLaw`).")
      .def(py::init<const Model &, const Eigen::MatrixXd &, double, double, double, double, double, bool, double>(),
           py::arg("model"), py::arg("stack"), py::arg("zmp_start"), py::arg("zmp_slope"), py::arg("nu"),
           py::arg("epsilon"), py::arg("singular_tol"), py::arg("clock") = false,
           py::arg("zmp_s_max") = std::numeric_limits<double>::infinity())
      .def("command", &law_command<Law>, py::arg("x"),
           "(tau_y, sddot) at the native state x; raises Singular when eq. 28 is singular.")
      .def_readonly("last_den", &Law::last_den)
      .def_readonly("last_scale", &Law::last_scale)
      .def_readonly("last_s", &Law::last_s);

  py::class_<RotationLaw, std::shared_ptr<RotationLaw>>(
      m, "RotationLaw", "The rotation phase's law for one stance side (`Controller.compute_rotation`).")
      .def(py::init<const Model &, const Eigen::MatrixXd &, const Eigen::VectorXd &, double, double, double,
                    double>(),
           py::arg("model"), py::arg("stack"), py::arg("pitch"), py::arg("s_r"), py::arg("nu"), py::arg("epsilon"),
           py::arg("singular_tol"))
      .def("command", &law_command<RotationLaw>, py::arg("x"),
           "(tau_y, sddot) at the native state x (the foot's pitch at x[2], its rate at x[11]).")
      .def_readonly("last_den", &RotationLaw::last_den)
      .def_readonly("last_scale", &RotationLaw::last_scale)
      .def_readonly("last_s", &RotationLaw::last_s);

  sample_type = PyStructSequence_NewType(&sample_desc);
  step_type = PyStructSequence_NewType(&step_desc);
  if (sample_type == nullptr || step_type == nullptr) throw py::error_already_set();
  m.attr("SampleResult") = py::reinterpret_borrow<py::object>(reinterpret_cast<PyObject *>(sample_type));
  m.attr("StepResult") = py::reinterpret_borrow<py::object>(reinterpret_cast<PyObject *>(step_type));

  py::class_<Stepper>(m, "Stepper", "Grid samples and RK4 steps of the closed loop, both stance sides.")
      .def(py::init<std::shared_ptr<Law>, std::shared_ptr<Law>, const Model &, const Model &, int, int, int, int,
                    const Model &, const Model &, int, int, int, int, bool>(),
           py::arg("left").none(false), py::arg("right").none(false), py::arg("left_floating"), py::arg("left_welded"),
           py::arg("left_sole_floating"), py::arg("left_sole_welded"), py::arg("left_torso_floating"),
           py::arg("left_base_floating"), py::arg("right_floating"), py::arg("right_welded"),
           py::arg("right_sole_floating"), py::arg("right_sole_welded"), py::arg("right_torso_floating"),
           py::arg("right_base_floating"), py::arg("shared"))
      .def("advance", &Stepper::advance, py::arg("side"), py::arg("x"), py::arg("h"), py::arg("mode"),
           py::arg("hold_tau") = py::none(), py::arg("hold_sddot") = 0.0)
      .def("sample", &Stepper::sample, py::arg("side"), py::arg("x"), py::arg("mode"),
           py::arg("hold_tau") = py::none(), py::arg("hold_sddot") = 0.0)
      .def("step", &Stepper::step, py::arg("side"), py::arg("x"), py::arg("h"), py::arg("mode"),
           py::arg("hold_tau") = py::none(), py::arg("hold_sddot") = 0.0)
      .def("swing_height", &Stepper::swing_height, py::arg("side"), py::arg("x"))
      .def("locate_touchdown", &Stepper::locate_touchdown_py, py::arg("side"), py::arg("x"), py::arg("h_max"),
           py::arg("mode"), py::arg("hold_tau") = py::none(), py::arg("hold_sddot") = 0.0,
           "Where the RK4 step of length h <= h_max from x under the mode's command puts the swing sole at z = 0 (`simulate.Run.locate_touchdown`, Brent's method): (h, RK4 steps taken).")
      .def("swing_pose", &Stepper::swing_pose_at, py::arg("side"), py::arg("x"))
      .def("set_torque_limit", &Stepper::set_torque_limit, py::arg("side"), py::arg("limit"))
      .def("set_force", &Stepper::set_force, py::arg("fx"), py::arg("fz"))
      .def_property_readonly("force", &Stepper::force, "The force (F_x, F_z) [N] on the torso CoM now set.")
      .def("generalized_force", &Stepper::generalized_force, py::arg("side"), py::arg("x"))
      .def_property_readonly("shared", &Stepper::shared, "Whether the plant takes the controller's terms.")
      .def("time_calls", &Stepper::time_calls, py::arg("side"), py::arg("x"), py::arg("n") = 20000)
      .def_readwrite("exact_cancellation", &Stepper::exact_cancellation,
                     "Whether a plant sharing the law's terms takes its commanded yddot (unclipped, unforced) "
                     "instead of solving M_y yddot = tau - h_y: the same to round-off, without a Cholesky solve.");

  py::class_<Loop>(m, "Loop",
                   "The single-support loop over grid samples until one that Python handles (`simulate.Run`).")
      .def(py::init<>())
      .def_readwrite("dt", &Loop::dt)
      .def_readwrite("heel_x", &Loop::heel_x)
      .def_readwrite("toe_x", &Loop::toe_x)
      .def_readwrite("mu", &Loop::mu)
      .def_readwrite("scuff", &Loop::scuff)
      .def_readwrite("max_step_time", &Loop::max_step_time)
      .def_readwrite("s_high", &Loop::s_high)
      .def_readwrite("lift_height", &Loop::lift_height)
      .def_readwrite("graze_band", &Loop::graze_band)
      .def_readwrite("zmp_start", &Loop::zmp_start)
      .def_readwrite("zmp_slope", &Loop::zmp_slope)
      .def_readwrite("zmp_s_max", &Loop::zmp_s_max)
      .def_readwrite("n_hold", &Loop::n_hold)
      .def_readwrite("log_every", &Loop::log_every)
      .def_readwrite("measures", &Loop::measures)
      .def_readwrite("t_start", &Loop::t_start)
      .def_readwrite("stance_x", &Loop::stance_x)
      .def_readwrite("next_edge", &Loop::next_edge)
      .def_readwrite("push_s", &Loop::push_s)
      .def_readwrite("s_r", &Loop::s_r)
      .def_readwrite("rotating", &Loop::rotating)
      .def_readwrite("pivot", &Loop::pivot)
      .def_readwrite("tippable", &Loop::tippable)
      .def_readwrite("measures_here", &Loop::measures_here)
      .def_readwrite("noisy", &Loop::noisy)
      .def_readwrite("q_std", &Loop::q_std)
      .def_readwrite("dq_std", &Loop::dq_std)
      .def_readwrite("delay_periods", &Loop::delay_periods)
      .def_readwrite("noise_used", &Loop::noise_used)
      .def(
          "set_noise",
          [](Loop & loop, const Arr & draws) {
            if (draws.ndim() != 1 || draws.shape(0) % 12 != 0)
              throw std::invalid_argument("the noise draws are 12 per control instant");
            loop.noise.assign(draws.data(), draws.data() + draws.shape(0));
            loop.noise_used = 0;
          },
          py::arg("draws"), "The noise's draws for the next control instants (12 each: q's 6, then qdot's).")
      .def_property(
          "measured",
          [](const Loop & loop) {
            py::list out;
            for (const State & m : loop.measured) out.append(state_array(m));
            return out;
          },
          [](Loop & loop, const std::vector<Arr> & states) {
            loop.measured.clear();
            for (const Arr & s : states) {
              if (s.ndim() != 1 || s.shape(0) != NX) throw std::invalid_argument("a measurement has 20 values");
              State m;
              std::copy(s.data(), s.data() + NX, m.begin());
              loop.measured.push_back(m);
            }
          },
          "The step's last measurements, oldest first (`Run.measure`).")
      .def("set_floating", &Loop::set_floating, py::arg("left"), py::arg("right"),
           "Per stance side, the q_f index of each role-ordered joint, for the log rows' q_f (`Biped.joint_indices`).")
      .def_readwrite("rows", &Loop::rows, "Rows of the log table used: the next row goes there.")
      .def("set_roles", &Loop::set_roles, py::arg("order"), py::arg("sign"),
           "Role order from native order for the log rows: q[i] = sign[i] y[order[i]] (`StanceModel`).")
      .def_readwrite("k", &Loop::k)
      .def_readwrite("armed", &Loop::armed)
      .def_readwrite("low_1", &Loop::low_1)
      .def_readwrite("low_2", &Loop::low_2)
      .def_property(
          "hold", [](const Loop & loop) -> py::object {
            if (!loop.has_hold) return py::none();
            return py::make_tuple(tau_array(loop.hold_tau), loop.hold_sddot);
          },
          [](Loop & loop, const py::object & hold) {
            if (hold.is_none()) {
              loop.has_hold = false;
              return;
            }
            const auto pair = hold.cast<std::pair<Arr, double>>();
            if (pair.first.ndim() != 1 || pair.first.shape(0) != NJ)
              throw std::invalid_argument("a held command needs tau with 6 values");
            loop.hold_tau = Eigen::Map<const Vec6>(pair.first.data());
            loop.hold_sddot = pair.second;
            loop.has_hold = true;
          },
          "The command held now, (tau_y, sddot), or None (the continuous law).")
      .def_readwrite("max_zmp_error", &Loop::max_zmp_error)
      .def_readwrite("min_normal_force", &Loop::min_normal_force)
      .def_readwrite("max_friction_ratio", &Loop::max_friction_ratio)
      .def_readwrite("max_abs_torque", &Loop::max_abs_torque)
      .def_readwrite("max_foot_pitch", &Loop::max_foot_pitch)
      .def_readwrite("saturated", &Loop::saturated)
      .def_readonly("processed", &Loop::processed, "Samples the last `run` kept.")
      .def("run", &run_loop<Stepper>, py::arg("stepper"), py::arg("side"), py::arg("x"), py::arg("table"))
      .def("run", &run_loop<RotationStepper>, py::arg("stepper"), py::arg("side"), py::arg("x"), py::arg("table"))
      .def("run", &run_loop<EarlyRotationStepper>, py::arg("stepper"), py::arg("side"), py::arg("x"), py::arg("table"));

  bind_toe_stepper<RotationLaw>(m, "RotationStepper",
                                 "Grid samples and RK4 steps of the rotation phase's closed loop, both stance sides.");
  bind_toe_stepper<Law>(m, "EarlyRotationStepper",
                        "Grid samples and RK4 steps of the flat-foot law on the plant turned about its toe before "
                        "s_r, both stance sides.");
}
