// The Pinocchio algorithms of `_stepper_pin.hpp`, instantiated for the axis-joint models only here.
#include "_stepper_pin.hpp"

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>

namespace zmp_stepper {

void crba(const Model & model, Data & data, const Eigen::VectorXd & q) {
  pin::crba(model, data, q, pin::Convention::WORLD);
}

const Eigen::VectorXd & nonlinear_effects(const Model & model, Data & data, const Eigen::VectorXd & q,
                                          const Eigen::VectorXd & v) {
  return pin::nonLinearEffects(model, data, q, v);
}

const Eigen::VectorXd & aba(const Model & model, Data & data, const Eigen::VectorXd & q, const Eigen::VectorXd & v,
                            const Eigen::VectorXd & tau) {
  return pin::aba(model, data, q, v, tau, pin::Convention::WORLD);
}

void forward_kinematics(const Model & model, Data & data, const Eigen::VectorXd & q) {
  pin::forwardKinematics(model, data, q);
}

const pin::SE3 & frame_placement(const Model & model, Data & data, pin::FrameIndex frame) {
  return pin::updateFramePlacement(model, data, frame);
}

void frame_jacobian(const Model & model, Data & data, const Eigen::VectorXd & q, pin::FrameIndex frame,
                    Eigen::Matrix<double, 6, Eigen::Dynamic> & J) {
  J.setZero();
  pin::computeFrameJacobian(model, data, q, frame, pin::LOCAL_WORLD_ALIGNED, J);
}

}  // namespace zmp_stepper
