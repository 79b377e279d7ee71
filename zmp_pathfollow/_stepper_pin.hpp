// The stance models' joint collection and the Pinocchio algorithms the extension runs on them, compiled
// in their own translation unit (`_stepper_pin.cpp`) so that it and the bindings compile in parallel.
#pragma once

#include <pinocchio/multibody.hpp>

namespace zmp_stepper {

namespace pin = pinocchio;

// The joints `native.model_spec` can describe: the six axis joints and '+' composites of them (and
// the mimic joint, which Pinocchio's Model and Data name in code common to all collections). Models
// over this collection instead of Pinocchio's default one (25 joint types) make every algorithm
// visitor dispatch over 8 types, which cuts the template instantiation, hence the compile time.
template <typename Scalar_, int Options_>
struct AxisJointCollectionTpl {
  typedef Scalar_ Scalar;
  static constexpr int Options = Options_;
  typedef pin::JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
  typedef pin::JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
  typedef pin::JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
  typedef pin::JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
  typedef pin::JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
  typedef pin::JointModelPrismaticTpl<Scalar, Options, 2> JointModelPZ;
  typedef pin::JointModelCompositeTpl<Scalar, Options, AxisJointCollectionTpl> JointModelComposite;
  typedef pin::JointModelMimicTpl<Scalar, Options, AxisJointCollectionTpl> JointModelMimic;
  typedef boost::variant<JointModelRX, JointModelRY, JointModelRZ, JointModelPX, JointModelPY, JointModelPZ,
                         boost::recursive_wrapper<JointModelComposite>, boost::recursive_wrapper<JointModelMimic>>
      JointModelVariant;

  typedef pin::JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
  typedef pin::JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
  typedef pin::JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
  typedef pin::JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
  typedef pin::JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
  typedef pin::JointDataPrismaticTpl<Scalar, Options, 2> JointDataPZ;
  typedef pin::JointDataCompositeTpl<Scalar, Options, AxisJointCollectionTpl> JointDataComposite;
  typedef pin::JointDataMimicTpl<Scalar, Options, AxisJointCollectionTpl> JointDataMimic;
  typedef boost::variant<JointDataRX, JointDataRY, JointDataRZ, JointDataPX, JointDataPY, JointDataPZ,
                         boost::recursive_wrapper<JointDataComposite>, boost::recursive_wrapper<JointDataMimic>>
      JointDataVariant;
};

using Model = pin::ModelTpl<double, 0, AxisJointCollectionTpl>;
using Data = pin::DataTpl<double, 0, AxisJointCollectionTpl>;
using JointModel = pin::JointModelTpl<double, 0, AxisJointCollectionTpl>;
using JointModelComposite = pin::JointModelCompositeTpl<double, 0, AxisJointCollectionTpl>;

// Pinocchio's crba (WORLD convention: upper triangle of data.M), nonLinearEffects (data.nle), aba
// (WORLD; data.ddq), forwardKinematics, updateFramePlacement and computeFrameJacobian.
void crba(const Model & model, Data & data, const Eigen::VectorXd & q);
const Eigen::VectorXd & nonlinear_effects(const Model & model, Data & data, const Eigen::VectorXd & q,
                                          const Eigen::VectorXd & v);
const Eigen::VectorXd & aba(const Model & model, Data & data, const Eigen::VectorXd & q, const Eigen::VectorXd & v,
                            const Eigen::VectorXd & tau);
void forward_kinematics(const Model & model, Data & data, const Eigen::VectorXd & q);
const pin::SE3 & frame_placement(const Model & model, Data & data, pin::FrameIndex frame);
// Pinocchio's computeFrameJacobian (LOCAL_WORLD_ALIGNED) of `frame` at q into J (6 x nv, zeroed first).
void frame_jacobian(const Model & model, Data & data, const Eigen::VectorXd & q, pin::FrameIndex frame,
                    Eigen::Matrix<double, 6, Eigen::Dynamic> & J);

}  // namespace zmp_stepper
