// Pinocchio behind the Dynamics interface. The model uses a joint collection of the 1-DoF
// revolute and prismatic joints only, which keeps the header-only build short.
#include "dynamics.hpp"

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>

#include <stdexcept>
#include <string>

namespace jointshield {

template <typename _Scalar, int _Options>
struct ArmJoints;

template <typename _Scalar, int _Options>
struct ArmJoints {
  typedef _Scalar Scalar;
  static constexpr int Options = _Options;

  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
  typedef pinocchio::JointModelRevoluteUnalignedTpl<Scalar, Options> JointModelRevoluteUnaligned;
  typedef pinocchio::JointModelRevoluteUnboundedTpl<Scalar, Options, 0> JointModelRUBX;
  typedef pinocchio::JointModelRevoluteUnboundedTpl<Scalar, Options, 1> JointModelRUBY;
  typedef pinocchio::JointModelRevoluteUnboundedTpl<Scalar, Options, 2> JointModelRUBZ;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 2> JointModelPZ;
  typedef pinocchio::JointModelPrismaticUnalignedTpl<Scalar, Options> JointModelPrismaticUnaligned;
  // Pinocchio's model code names the mimic joint, so the collection must hold it.
  typedef pinocchio::JointModelMimicTpl<Scalar, Options, ::jointshield::ArmJoints> JointModelMimic;
  typedef boost::variant<JointModelRX, JointModelRY, JointModelRZ, JointModelRevoluteUnaligned, JointModelRUBX,
                         JointModelRUBY, JointModelRUBZ, JointModelPX, JointModelPY, JointModelPZ,
                         JointModelPrismaticUnaligned, boost::recursive_wrapper<JointModelMimic>>
      JointModelVariant;

  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
  typedef pinocchio::JointDataRevoluteUnalignedTpl<Scalar, Options> JointDataRevoluteUnaligned;
  typedef pinocchio::JointDataRevoluteUnboundedTpl<Scalar, Options, 0> JointDataRUBX;
  typedef pinocchio::JointDataRevoluteUnboundedTpl<Scalar, Options, 1> JointDataRUBY;
  typedef pinocchio::JointDataRevoluteUnboundedTpl<Scalar, Options, 2> JointDataRUBZ;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 2> JointDataPZ;
  typedef pinocchio::JointDataPrismaticUnalignedTpl<Scalar, Options> JointDataPrismaticUnaligned;
  typedef pinocchio::JointDataMimicTpl<Scalar, Options, ::jointshield::ArmJoints> JointDataMimic;
  typedef boost::variant<JointDataRX, JointDataRY, JointDataRZ, JointDataRevoluteUnaligned, JointDataRUBX,
                         JointDataRUBY, JointDataRUBZ, JointDataPX, JointDataPY, JointDataPZ,
                         JointDataPrismaticUnaligned, boost::recursive_wrapper<JointDataMimic>>
      JointDataVariant;
};

using Model = pinocchio::ModelTpl<double, 0, ArmJoints>;
using Data = pinocchio::DataTpl<double, 0, ArmJoints>;
using JointModel = Model::JointModel;

namespace {

JointModel make_joint(const JointSpec& j) {
  switch (j.kind) {
    case JointKind::RX: return ArmJoints<double, 0>::JointModelRX();
    case JointKind::RY: return ArmJoints<double, 0>::JointModelRY();
    case JointKind::RZ: return ArmJoints<double, 0>::JointModelRZ();
    case JointKind::RevoluteUnaligned: return ArmJoints<double, 0>::JointModelRevoluteUnaligned(j.axis);
    case JointKind::RUBX: return ArmJoints<double, 0>::JointModelRUBX();
    case JointKind::RUBY: return ArmJoints<double, 0>::JointModelRUBY();
    case JointKind::RUBZ: return ArmJoints<double, 0>::JointModelRUBZ();
    case JointKind::PX: return ArmJoints<double, 0>::JointModelPX();
    case JointKind::PY: return ArmJoints<double, 0>::JointModelPY();
    case JointKind::PZ: return ArmJoints<double, 0>::JointModelPZ();
    case JointKind::PrismaticUnaligned: return ArmJoints<double, 0>::JointModelPrismaticUnaligned(j.axis);
  }
  throw std::invalid_argument("unknown joint kind " + std::to_string(static_cast<int>(j.kind)));
}

}  // namespace

struct Dynamics::Impl {
  Model model;
  Data data;
  Vec armature;
  explicit Impl(const Model& m) : model(m), data(m), armature(m.armature) {}
};

Dynamics::Dynamics(const std::vector<JointSpec>& joints, const Vec& armature, const Eigen::Vector3d& gravity) {
  Model model;
  for (std::size_t i = 0; i < joints.size(); ++i) {
    const JointSpec& j = joints[i];
    if (j.parent < 0 || static_cast<std::size_t>(j.parent) > i) {
      throw std::invalid_argument("joint " + std::to_string(i + 1) + " has parent " + std::to_string(j.parent) +
                                  ", not an earlier joint");
    }
    pinocchio::SE3 placement(j.rotation, j.translation);
    auto id = model.addJoint(static_cast<pinocchio::JointIndex>(j.parent), make_joint(j), placement,
                             "joint" + std::to_string(i + 1));
    model.appendBodyToJoint(id, pinocchio::Inertia(j.mass, j.lever, j.inertia), pinocchio::SE3::Identity());
  }
  if (armature.size() != model.nv) {
    throw std::invalid_argument("armature has " + std::to_string(armature.size()) + " entries for " +
                                std::to_string(model.nv) + " DoFs");
  }
  model.armature = armature;
  model.gravity.linear(gravity);
  model.gravity.angular().setZero();
  impl_ = std::make_unique<Impl>(model);
}

Dynamics::Dynamics(const Dynamics& other) : impl_(std::make_unique<Impl>(other.impl_->model)) {}

Dynamics::~Dynamics() = default;

int Dynamics::nq() const { return impl_->model.nq; }
int Dynamics::nv() const { return impl_->model.nv; }

std::vector<int> Dynamics::idx_q() const {
  std::vector<int> out;
  for (int i = 1; i < impl_->model.njoints; ++i) out.push_back(impl_->model.idx_qs[i]);
  return out;
}

std::vector<int> Dynamics::idx_v() const {
  std::vector<int> out;
  for (int i = 1; i < impl_->model.njoints; ++i) out.push_back(impl_->model.idx_vs[i]);
  return out;
}

void Dynamics::forward(const double* q, const double* v, const Vec& tau, Vec& a) {
  Model& m = impl_->model;
  a = pinocchio::aba(m, impl_->data, ConstMap(q, m.nq), ConstMap(v, m.nv), tau);
}

void Dynamics::forward_raised(const double* q, const double* v, const Vec& tau, const std::vector<int>& dofs,
                              const Vec& extra, Vec& a) {
  Model& m = impl_->model;
  for (std::size_t k = 0; k < dofs.size(); ++k) m.armature[dofs[k]] = impl_->armature[dofs[k]] + extra[k];
  a = pinocchio::aba(m, impl_->data, ConstMap(q, m.nq), ConstMap(v, m.nv), tau);
  for (int dof : dofs) m.armature[dof] = impl_->armature[dof];
}

void Dynamics::inverse_mass(const double* q, Mat& out) {
  Model& m = impl_->model;
  pinocchio::computeMinverse(m, impl_->data, ConstMap(q, m.nq));
  out = impl_->data.Minv;
  out.triangularView<Eigen::StrictlyLower>() = out.transpose().triangularView<Eigen::StrictlyLower>();
}

void Dynamics::gravity(const double* q, Vec& out) {
  Model& m = impl_->model;
  out = pinocchio::computeGeneralizedGravity(m, impl_->data, ConstMap(q, m.nq));
}

void Dynamics::integrate(const Vec& q, const Vec& dq, Vec& out) { out = pinocchio::integrate(impl_->model, q, dq); }

void Dynamics::euler_period(Vec& q, Vec& v, const Vec& tau, double h, int nsub, const std::vector<int>& q_limited,
                            const Vec& lower, const Vec& upper, Vec& worst) {
  Model& m = impl_->model;
  const auto nl = static_cast<Eigen::Index>(q_limited.size());
  worst.resize(nl);
  auto distances = [&](bool first) {
    for (Eigen::Index k = 0; k < nl; ++k) {
      const double x = q[q_limited[k]];
      const double d = std::min(x - lower[k], upper[k] - x);
      worst[k] = first ? d : std::min(worst[k], d);
    }
  };
  distances(true);
  Vec step(m.nv);
  for (int s = 0; s < nsub; ++s) {
    v += h * pinocchio::aba(m, impl_->data, q, v, tau);
    step = v * h;
    q = pinocchio::integrate(m, q, step);
    distances(false);
  }
}

}  // namespace jointshield
