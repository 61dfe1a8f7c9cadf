// The robot's dynamics for the compiled shield step: a Pinocchio model rebuilt from the Python
// model's joints and inertias, behind an interface that needs only Eigen.
#pragma once

#include <Eigen/Core>

#include <memory>
#include <vector>

namespace jointshield {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using ConstMap = Eigen::Map<const Vec>;

// The joint kinds the compiled step rebuilds (1-DoF revolute and prismatic joints).
enum class JointKind : int {
  RX = 0, RY, RZ, RevoluteUnaligned, RUBX, RUBY, RUBZ, PX, PY, PZ, PrismaticUnaligned
};

// One joint of the model, in the model's order: its kind, parent joint, placement in the
// parent (rotation, translation), axis (unaligned kinds) and the inertia of its body.
struct JointSpec {
  JointKind kind;
  int parent;
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  Eigen::Vector3d axis;
  double mass;
  Eigen::Vector3d lever;
  Eigen::Matrix3d inertia;
};

class Dynamics {
 public:
  Dynamics(const std::vector<JointSpec>& joints, const Vec& armature, const Eigen::Vector3d& gravity);
  Dynamics(const Dynamics& other);
  Dynamics& operator=(const Dynamics&) = delete;
  ~Dynamics();

  int nq() const;
  int nv() const;
  // The first configuration and velocity index of each joint, in the model's order.
  std::vector<int> idx_q() const;
  std::vector<int> idx_v() const;

  // a = M(q)^-1 (tau - h(q, v)): one ABA.
  void forward(const double* q, const double* v, const Vec& tau, Vec& a);
  // The same with the armature of the DoFs `dofs` raised by `extra` (restored after).
  void forward_raised(const double* q, const double* v, const Vec& tau, const std::vector<int>& dofs,
                      const Vec& extra, Vec& a);
  // M(q)^-1, both triangles.
  void inverse_mass(const double* q, Mat& out);
  // g(q).
  void gravity(const double* q, Vec& out);
  // q ⊕ dq (Pinocchio's integrate), into out.
  void integrate(const Vec& q, const Vec& dq, Vec& out);
  // One control period of `nsub` semi-implicit Euler steps of `h` under the torque `tau`
  // (v += h a, q = integrate(q, h v)), into q and v; `worst` (the size of `q_limited`) the
  // smallest distance of q[q_limited] to [lower, upper] over the period, the start included.
  void euler_period(Vec& q, Vec& v, const Vec& tau, double h, int nsub, const std::vector<int>& q_limited,
                    const Vec& lower, const Vec& upper, Vec& worst);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace jointshield
