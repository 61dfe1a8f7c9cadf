// simulation.simulate's loop over the control periods, compiled: the measured state with its
// noise, the controller (a Python callable, called back), the delay, the torque interface
// (actuator.ActuatorState), the effort clip, the external torque (called back) and the plant's
// semi-implicit Euler period (Dynamics::euler_period), writing the trajectory's rows.
#include "loop.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <utility>
#include <vector>

#include "arrays.hpp"
#include "dynamics.hpp"

namespace py = pybind11;

namespace jointshield {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

using Rows = py::array_t<double, py::array::c_style>;

// actuator.ActuatorState: the last command that went through, and the commands counted as
// changing faster than the rate.
struct Interface {
  double gain = 1.0;
  Vec step_limit;
  bool limit_rate = false, adds_gravity = false, any_limit = false;
  Vec last;
  long excess_steps = 0;
  double worst_excess = 0.0;
};

class Loop {
 public:
  Loop(py::object plant, double h, int nsub, std::vector<int> q_limited, Vec lower, Vec upper,
       std::vector<int> v_limited, Vec effort, bool clip, int delay, double q_noise, double v_noise,
       py::object actuator)
      : plant_obj_(std::move(plant)), plant_(plant_obj_.cast<Dynamics&>()), h_(h), nsub_(nsub),
        q_limited_(std::move(q_limited)), lower_(std::move(lower)), upper_(std::move(upper)),
        v_limited_(std::move(v_limited)), effort_(std::move(effort)), clip_(clip), delay_(delay),
        q_noise_(q_noise), v_noise_(v_noise) {
    const int nv = plant_.nv();
    if (effort_.size() != nv || lower_.size() != static_cast<Eigen::Index>(q_limited_.size()) ||
        upper_.size() != lower_.size() || v_limited_.size() != q_limited_.size()) {
      throw py::value_error("Loop: effort (nv,), and q_limited, v_limited, lower, upper of one size");
    }
    for (int i : q_limited_) {
      if (i < 0 || i >= plant_.nq()) throw py::value_error("Loop: a limited configuration index is out of range");
    }
    for (int i : v_limited_) {
      if (i < 0 || i >= nv) throw py::value_error("Loop: a limited DoF index is out of range");
    }
    if (nsub_ < 1 || delay_ < 0) throw py::value_error("Loop: nsub >= 1 and delay >= 0");
    if (!actuator.is_none()) {
      auto d = actuator.cast<py::dict>();
      Interface a;
      a.gain = d["gain"].cast<double>();
      a.step_limit = d["step_limit"].cast<Vec>();
      a.limit_rate = d["limit_rate"].cast<bool>();
      a.adds_gravity = d["adds_gravity"].cast<bool>();
      a.last = d["last"].cast<Vec>();
      if (a.step_limit.size() != nv || a.last.size() != nv) throw py::value_error("Loop: actuator entries (nv,)");
      a.any_limit = (a.step_limit.array().abs() < kInf).any();
      interface_ = a;
      has_interface_ = true;
    }
  }

  // Periods k0..k1-1; returns (the last row written, 0: done, 1: diverged, 2: stopped on a violation).
  std::pair<int, int> run(py::object controller, py::object external, py::object command_check,
                          py::object external_check, Rows T, Rows Q, Rows V, Rows NOM, Rows TAU, Rows APP, Rows MAR,
                          Rows noise, int k0, int k1, bool stop_on_violation);

  py::object last() const { return has_interface_ ? py::object(array(interface_.last)) : py::object(py::none()); }
  long excess_steps() const { return interface_.excess_steps; }
  double worst_excess() const { return interface_.worst_excess; }

 private:
  Vec called(py::handle f, py::handle check, double t, const Vec& q, const Vec& v);
  Vec interfaced(const Vec& command, const Vec& q);

  py::object plant_obj_;
  Dynamics& plant_;
  double h_;
  int nsub_;
  std::vector<int> q_limited_;
  Vec lower_, upper_;
  std::vector<int> v_limited_;
  Vec effort_;
  bool clip_;
  int delay_;
  double q_noise_, v_noise_;
  bool has_interface_ = false;
  Interface interface_;
  std::deque<Vec> pending_;
};

// f(t, q.copy(), v.copy()) as a float vector of nv: taken as it is where it is a finite float64
// vector, else through check(out, t), which converts it or raises as the Python loop does.
Vec Loop::called(py::handle f, py::handle check, double t, const Vec& q, const Vec& v) {
  const int nv = plant_.nv();
  py::object out = f(t, array(q), array(v));
  const double* p = finite_vector(out, nv);
  if (p == nullptr) {
    py::object fixed = check(out, t);
    p = finite_vector(fixed, nv);
    if (p == nullptr) throw py::value_error("Loop: the check returned no finite float64 vector");
    return ConstMap(p, nv);
  }
  return ConstMap(p, nv);
}

// ActuatorState.__call__: the torque the joints get for `command` at the configuration q.
Vec Loop::interfaced(const Vec& command, const Vec& q) {
  Interface& a = interface_;
  Vec y = a.gain != 1.0 ? Vec(a.last + a.gain * (command - a.last)) : command;
  const Vec change = y - a.last;
  const double excess = (change.array().abs() - a.step_limit.array()).maxCoeff();
  if (excess > 1e-9 * std::max(1.0, y.array().abs().maxCoeff())) {
    ++a.excess_steps;
    a.worst_excess = std::max(a.worst_excess, excess);
  }
  if (a.limit_rate && a.any_limit) {
    y = a.last + change.cwiseMax(-a.step_limit).cwiseMin(a.step_limit);
  }
  a.last = y;
  if (a.adds_gravity) {
    Vec g;
    plant_.gravity(q.data(), g);
    return y + g;
  }
  return y;
}

std::pair<int, int> Loop::run(py::object controller, py::object external, py::object command_check,
                              py::object external_check, Rows T, Rows Q, Rows V, Rows NOM, Rows TAU, Rows APP,
                              Rows MAR, Rows noise, int k0, int k1, bool stop_on_violation) {
  const int nq = plant_.nq(), nv = plant_.nv();
  const int kinds = (q_noise_ > 0.0) + (v_noise_ > 0.0);
  if (Q.ndim() != 2 || Q.shape(1) != nq || k0 < 0 || k1 < k0 || Q.shape(0) <= k1 || T.shape(0) <= k1) {
    throw py::value_error("Loop.run: rows k0..k1 of T (n + 1,) and Q (n + 1, nq)");
  }
  for (Rows* x : {&V, &NOM, &TAU, &APP, &MAR}) {
    if (x->ndim() != 2 || x->shape(0) != Q.shape(0) || x->shape(1) != nv) throw py::value_error("Loop.run: rows (n + 1, nv)");
  }
  if (kinds && (noise.ndim() != 3 || noise.shape(0) != k1 - k0 || noise.shape(1) != kinds || noise.shape(2) != nv)) {
    throw py::value_error("Loop.run: noise (k1 - k0, kinds, nv)");
  }
  auto row = [](Rows& x, int k) { return Eigen::Map<Vec>(x.mutable_data(k, 0), x.shape(1)); };
  Vec q = row(Q, k0), v = row(V, k0), qm, vm, worst, dq(nv);
  const bool with_external = !external.is_none();
  for (int k = k0; k < k1; ++k) {
    const double t = T.at(k);
    qm = q;
    vm = v;
    if (kinds) {  // simulation._measured, from the noise drawn for the period
      const double* z = noise.data(k - k0, 0, 0);
      if (q_noise_ > 0.0) {
        dq = 0.0 + q_noise_ * ConstMap(z, nv).array();
        plant_.integrate(q, dq, qm);
        z += nv;
      }
      if (v_noise_ > 0.0) vm = v + (0.0 + v_noise_ * ConstMap(z, nv).array()).matrix();
    }
    const Vec cmd = called(controller, command_check, t, qm, vm);
    py::object nominal = py::getattr(controller, "last_nominal", py::none());
    const double* np_ = nominal.is_none() ? cmd.data() : finite_vector(nominal, nv);
    if (np_ != nullptr) {
      row(NOM, k) = ConstMap(np_, nv);
    } else {  // NOM[k] = nominal, as NumPy assigns it
      NOM[py::int_(k)] = nominal;
    }
    row(TAU, k) = cmd;
    pending_.push_back(cmd);
    Vec applied = pending_.front();
    if (static_cast<int>(pending_.size()) > delay_) pending_.pop_front();
    if (has_interface_) applied = interfaced(applied, q);
    if (clip_) applied = applied.cwiseMax(-effort_).cwiseMin(effort_);
    row(APP, k) = applied;
    if (with_external) applied += called(external, external_check, t, q, v);
    plant_.euler_period(q, v, applied, h_, nsub_, q_limited_, lower_, upper_, worst);
    if (!(q.allFinite() && v.allFinite())) return {k + 1, 1};
    row(Q, k + 1) = q;
    row(V, k + 1) = v;
    auto margin = row(MAR, k + 1);
    margin.setConstant(kInf);
    bool crossed = false;
    for (std::size_t j = 0; j < v_limited_.size(); ++j) {
      margin[v_limited_[j]] = worst[static_cast<Eigen::Index>(j)];
      crossed = crossed || worst[static_cast<Eigen::Index>(j)] < 0.0;
    }
    if (stop_on_violation && crossed) return {k + 1, 2};
  }
  return {k1, 0};
}

}  // namespace

void bind_loop(py::module_& m) {
  py::class_<Loop>(m, "Loop", "simulation.simulate's loop over the control periods, compiled.")
      .def(py::init<py::object, double, int, std::vector<int>, Vec, Vec, std::vector<int>, Vec, bool, int, double,
                    double, py::object>(),
           py::arg("plant"), py::arg("h"), py::arg("nsub"), py::arg("q_limited"), py::arg("lower"), py::arg("upper"),
           py::arg("v_limited"), py::arg("effort"), py::arg("clip"), py::arg("delay"), py::arg("q_noise"),
           py::arg("v_noise"), py::arg("actuator"))
      .def("run", &Loop::run, py::arg("controller"), py::arg("external"), py::arg("command_check"),
           py::arg("external_check"), py::arg("T").noconvert(), py::arg("Q").noconvert(),
           py::arg("V").noconvert(), py::arg("NOM").noconvert(), py::arg("TAU").noconvert(), py::arg("APP").noconvert(),
           py::arg("MAR").noconvert(), py::arg("noise").noconvert(), py::arg("k0"), py::arg("k1"),
           py::arg("stop_on_violation"),
           "Periods k0..k1 - 1 into the rows: (the last row written, 0 done | 1 diverged | 2 stopped on a "
           "violation).")
      .def_property_readonly("last", &Loop::last, "The actuator's last command, or None without one.")
      .def_property_readonly("excess_steps", &Loop::excess_steps)
      .def_property_readonly("worst_excess", &Loop::worst_excess);
}

}  // namespace jointshield
