// The Python module jointshield.shield.native: the compiled step (jointshield.shield.cpp).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <eiquadprog/config.hpp>
#include <pinocchio/config.hpp>

#include <cmath>
#include <string>

#include "arrays.hpp"
#include "loop.hpp"
#include "step.hpp"

namespace py = pybind11;
using jointshield::Config;
using jointshield::Dynamics;
using jointshield::JointKind;
using jointshield::JointSpec;
using jointshield::Step;
using jointshield::Vec;
using jointshield::array;
using jointshield::finite_vector;

namespace {

const double* checked(py::handle h, py::ssize_t n, const char* what) {
  const double* p = finite_vector(h, n);
  if (p == nullptr) throw py::value_error(std::string(what) + " must be a finite float64 vector of " + std::to_string(n));
  return p;
}

template <typename T>
T item(const py::dict& d, const char* key) {
  if (!d.contains(key)) throw py::key_error(std::string("native step configuration lacks ") + key);
  return d[key].cast<T>();
}

std::vector<int> indices(const py::dict& d, const char* key) { return item<std::vector<int>>(d, key); }

Config make_config(const py::dict& d) {
  Config c;
  c.nq = item<int>(d, "nq");
  c.nv = item<int>(d, "nv");
  c.limited = indices(d, "limited");
  c.q_limited = indices(d, "q_limited");
  c.effort = item<Vec>(d, "effort");
  c.clip = item<bool>(d, "clip");
  c.rate_limited = item<bool>(d, "rate_limited");
  c.filter_gain = item<double>(d, "filter_gain");
  c.gravity_from_robot = item<bool>(d, "gravity_from_robot");
  c.outside_raise = item<bool>(d, "outside_raise");
  c.margin = item<Vec>(d, "margin");
  c.center = item<Vec>(d, "center");
  c.inner = item<Vec>(d, "inner");
  c.band = item<Vec>(d, "band");
  c.strength = item<Vec>(d, "strength");
  c.damping = item<Vec>(d, "damping");
  c.inertia = item<Vec>(d, "inertia");
  c.brake_acceleration = item<Vec>(d, "brake_acceleration");
  c.inertia_error = item<double>(d, "inertia_error");
  c.reference_speed = item<Vec>(d, "reference_speed");
  c.recovery_speed = item<Vec>(d, "recovery_speed");
  c.recovery_ramp = item<Vec>(d, "recovery_ramp");
  c.speed_limit = item<Vec>(d, "speed_limit");
  c.velocity_rows = indices(d, "velocity_rows");
  c.control_dt = item<double>(d, "control_dt");
  c.govern_velocity = item<bool>(d, "govern_velocity");
  c.brake_jerk = item<Vec>(d, "brake_jerk");
  c.halfrange = item<Vec>(d, "halfrange");
  c.acceleration_bound = item<Vec>(d, "acceleration_bound");
  c.torque_rate = item<Vec>(d, "torque_rate");
  c.horizon = item<double>(d, "horizon");
  const auto nl = static_cast<Eigen::Index>(c.limited.size());
  for (const Vec* x : {&c.effort, &c.speed_limit, &c.brake_jerk, &c.acceleration_bound, &c.torque_rate}) {
    if (x->size() != c.nv) throw py::value_error("a per-DoF entry of the native step configuration has the wrong size");
  }
  for (const Vec* x : {&c.margin, &c.center, &c.inner, &c.band, &c.strength, &c.damping, &c.inertia,
                       &c.brake_acceleration, &c.reference_speed, &c.recovery_speed, &c.recovery_ramp,
                       &c.halfrange}) {
    if (x->size() != nl) throw py::value_error("a per-limited-DoF entry of the native step configuration has the wrong size");
  }
  if (static_cast<Eigen::Index>(c.q_limited.size()) != nl) throw py::value_error("q_limited and limited differ in size");
  for (int i : c.limited) {
    if (i < 0 || i >= c.nv) throw py::value_error("a limited DoF index is out of range");
  }
  for (int i : c.q_limited) {
    if (i < 0 || i >= c.nq) throw py::value_error("a limited configuration index is out of range");
  }
  for (int i : c.velocity_rows) {
    if (i < 0 || i >= c.nv) throw py::value_error("a velocity-row index is out of range");
  }
  return c;
}

// (kind, parent, rotation 3x3, translation 3, axis 3, mass, lever 3, inertia 3x3) per joint
std::vector<JointSpec> make_joints(const py::list& joints) {
  std::vector<JointSpec> out;
  for (py::handle h : joints) {
    auto t = h.cast<py::tuple>();
    if (t.size() != 8) throw py::value_error("a joint is (kind, parent, rotation, translation, axis, mass, lever, inertia)");
    JointSpec j;
    const int kind = t[0].cast<int>();
    if (kind < 0 || kind > static_cast<int>(JointKind::PrismaticUnaligned)) throw py::value_error("unknown joint kind");
    j.kind = static_cast<JointKind>(kind);
    j.parent = t[1].cast<int>();
    j.rotation = t[2].cast<Eigen::Matrix3d>();
    j.translation = t[3].cast<Eigen::Vector3d>();
    j.axis = t[4].cast<Eigen::Vector3d>();
    j.mass = t[5].cast<double>();
    j.lever = t[6].cast<Eigen::Vector3d>();
    j.inertia = t[7].cast<Eigen::Matrix3d>();
    out.push_back(j);
  }
  return out;
}

Step make_step(const Dynamics& dyn, const py::dict& config) {
  Config c = make_config(config);
  if (c.nq != dyn.nq() || c.nv != dyn.nv()) throw py::value_error("the configuration's sizes differ from the model's");
  return Step(c, dyn);
}

}  // namespace

PYBIND11_MODULE(native, m) {
  m.doc() = "The compiled shield step (see jointshield.shield.compiled).";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  m.attr("EIQUADPROG_VERSION") = EIQUADPROG_VERSION;
  py::list names;
  for (const char* name : {"EIQUADPROG_VERSION", "Loop", "Model", "PINOCCHIO_VERSION", "Step", "solve_qp"}) names.append(name);
  m.attr("__all__") = names;
  m.def(
      "solve_qp",
      [](const Vec& H, const jointshield::Mat& A, const Vec& bu, const Vec& bl, int bounded) -> py::object {
        if (A.cols() != H.size() || bu.size() != bl.size() || bu.size() != bounded + A.rows() || bounded < 0 ||
            bounded > H.size()) {
          throw py::value_error("solve_qp: H (n,), A (m, n), bu and bl (bounded + m,)");
        }
        Vec x;
        if (!jointshield::solve_qp(H, A, bu, bl, bounded, x)) return py::none();
        return array(x);
      },
      py::arg("H"), py::arg("A"), py::arg("bu"), py::arg("bl"), py::arg("bounded"),
      "The filter's quadratic program by eiquadprog: min sum H x^2 within bl <= x <= bu (the first "
      "`bounded` entries) and bl <= A x <= bu (the rest); None where it stops short.");
  py::class_<Dynamics>(m, "Model", "The model the compiled step rebuilds, and Pinocchio's algorithms on it.")
      .def(py::init([](const py::list& joints, const Vec& armature, const Eigen::Vector3d& gravity) {
             return Dynamics(make_joints(joints), armature, gravity);
           }),
           py::arg("joints"), py::arg("armature"), py::arg("gravity"))
      .def_property_readonly("nq", &Dynamics::nq)
      .def_property_readonly("nv", &Dynamics::nv)
      .def_property_readonly("idx_q", &Dynamics::idx_q)
      .def_property_readonly("idx_v", &Dynamics::idx_v)
      .def(
          "aba",
          [](Dynamics& d, py::handle q, py::handle v, py::handle tau) {
            Vec a(d.nv());
            d.forward(checked(q, d.nq(), "q"), checked(v, d.nv(), "v"),
                      jointshield::ConstMap(checked(tau, d.nv(), "tau"), d.nv()), a);
            return array(a);
          },
          "M(q)^-1 (tau - h(q, v)) by Pinocchio's ABA.")
      .def(
          "minverse",
          [](Dynamics& d, py::handle q) {
            jointshield::Mat out;
            d.inverse_mass(checked(q, d.nq(), "q"), out);
            return out;
          },
          "M(q)^-1 by Pinocchio's computeMinverse, both triangles.")
      .def(
          "gravity",
          [](Dynamics& d, py::handle q) {
            Vec out;
            d.gravity(checked(q, d.nq(), "q"), out);
            return array(out);
          },
          "g(q) by Pinocchio's computeGeneralizedGravity.")
      .def(
          "euler_period",
          [](Dynamics& d, py::handle q, py::handle v, py::handle tau, double h, int nsub,
             const std::vector<int>& q_limited, const Vec& lower, const Vec& upper) {
            if (lower.size() != static_cast<Eigen::Index>(q_limited.size()) || upper.size() != lower.size()) {
              throw py::value_error("euler_period: q_limited, lower and upper differ in size");
            }
            for (int i : q_limited) {
              if (i < 0 || i >= d.nq()) throw py::value_error("euler_period: a limited index is out of range");
            }
            const double* qp = finite_vector(q, d.nq());
            const double* vp = finite_vector(v, d.nv());
            const double* tp = finite_vector(tau, d.nv());
            if (qp == nullptr || vp == nullptr || tp == nullptr) return py::object(py::none());
            Vec qn = jointshield::ConstMap(qp, d.nq()), vn = jointshield::ConstMap(vp, d.nv());
            Vec worst;
            d.euler_period(qn, vn, jointshield::ConstMap(tp, d.nv()), h, nsub, q_limited, lower, upper, worst);
            return py::object(py::make_tuple(array(qn), array(vn), array(worst)));
          },
          py::arg("q"), py::arg("v"), py::arg("tau"), py::arg("h"), py::arg("nsub"), py::arg("q_limited"),
          py::arg("lower"), py::arg("upper"),
          "One control period of semi-implicit Euler steps: (q, v, the smallest limit distances), or None "
          "where an input is not a finite float vector.");
  jointshield::bind_loop(m);
  py::class_<Step>(m, "Step")
      .def(py::init(&make_step), py::arg("model"), py::arg("config"))
      .def(
          "torque",
          [](Step& s, py::handle q, py::handle v, py::handle tau, py::handle applied) -> py::object {
            const Config& c = s.config();
            const double* qp = finite_vector(q, c.nq);
            const double* vp = finite_vector(v, c.nv);
            const double* tp = finite_vector(tau, c.nv);
            const double* ap = nullptr;
            if (!applied.is_none()) ap = finite_vector(applied, c.nv);
            py::array_t<double> out(c.nv);
            if (qp == nullptr || vp == nullptr || tp == nullptr || (ap == nullptr && !applied.is_none()) ||
                !s.torque(qp, vp, tp, ap, out.mutable_data())) {
              ++s.handed_off;
              return py::none();
            }
            ++s.answered;
            return std::move(out);
          },
          py::arg("q"), py::arg("v"), py::arg("tau"), py::arg("applied") = py::none(),
          "The shield's torque, or None where the Python step must take the call.")
      .def(
          "predict",
          [](Step& s, py::handle q, py::handle v, py::handle sent) -> py::object {
            const Config& c = s.config();
            const double* qp = finite_vector(q, c.nq);
            const double* vp = finite_vector(v, c.nv);
            if (qp == nullptr || vp == nullptr || !py::isinstance<py::array_t<double>>(sent)) return py::none();
            auto taus = py::reinterpret_borrow<py::array>(sent);
            if (!taus.dtype().is(py::dtype::of<double>()) || !(taus.flags() & py::array::c_style) || taus.ndim() != 2 ||
                taus.shape(1) != c.nv) {
              return py::none();
            }
            const auto k = static_cast<int>(taus.shape(0));
            const double* tp = static_cast<const double*>(taus.data());
            for (py::ssize_t i = 0; i < taus.size(); ++i) {
              if (!std::isfinite(tp[i])) return py::none();
            }
            Vec qn = jointshield::ConstMap(qp, c.nq), vn = jointshield::ConstMap(vp, c.nv);
            s.predict(qn, vn, tp, k);
            return py::make_tuple(array(qn), array(vn));
          },
          py::arg("q"), py::arg("v"), py::arg("sent"),
          "Shield.predict: (q, v) after the torques sent (k, nv), or None where an input is not a finite "
          "float64 array.")
      .def_property(
          "last",
          [](const Step& s) -> py::object {
            if (!s.has_last()) return py::none();
            return array(s.last());
          },
          [](Step& s, py::handle value) {
            if (value.is_none()) {
              s.clear_last();
            } else {
              s.set_last(checked(value, s.config().nv, "last"));
            }
          },
          "The torque history (the torque applied now), or None.")
      .def_readonly("answered", &Step::answered, "How many torque() calls it answered.")
      .def_readonly("handed_off", &Step::handed_off, "How many torque() calls it handed to the Python step.")
      .def_readonly("filtered", &Step::filtered, "How many of the answered calls the filter decided.")
      .def("__copy__", [](const Step& s) { return Step(s); })
      .def("__deepcopy__", [](const Step& s, py::dict) { return Step(s); }, py::arg("memo"));
}
