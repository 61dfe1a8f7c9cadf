// The compiled shield step; each function names the Python code it mirrors, and keeps its
// order of operations so that the two agree to rounding.
#include "step.hpp"

#include "kernels.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace jointshield {

using namespace kernels;  // NOLINT

Step::Step(const Config& config, const Dynamics& dynamics) : c_(config), dyn_(dynamics) {
  const int nv = c_.nv;
  nl_ = static_cast<int>(c_.limited.size());
  box_lo_ = c_.clip ? Vec(-c_.effort) : Vec::Constant(nv, -kInf);
  box_hi_ = c_.clip ? c_.effort : Vec::Constant(nv, kInf);
  rate_step_ = c_.torque_rate * c_.control_dt;
  scale_.resize(nv);
  for (int i = 0; i < nv; ++i) {
    const double e = c_.effort[i];
    scale_[i] = e > 0.0 && std::isfinite(e) ? e : 1.0;
  }
  envelope_e_ = c_.rate_limited ? c_.inertia_error : 0.0;
  for (Vec* x : {&offset_, &command_, &ta_, &last_in_, &held_, &lower_, &upper_, &free_, &gather_free_, &tau_, &a_,
                 &rhs_, &result_}) {
    x->resize(nv);
  }
  for (Vec* x : {&ql_, &sig_, &f1_, &f2_, &jerk_, &extra_, &vsq_}) x->resize(nl_);
  zeros_ = Vec::Zero(nv);
  last_.resize(nv);
}

void Step::set_last(const double* value) {
  last_ = ConstMap(value, c_.nv);
  has_last_ = true;
}

void Step::clamp_out(Vec& x) const {
  for (int i = 0; i < c_.nv; ++i) x[i] = std::min(std::max(x[i], lower_[i]), upper_[i]);
}

// Shield.torque: the inputs, the rate box, the interface's filter, then the transparent path
// or the whole step, and what is sent.
void Step::predict(Vec& q, Vec& v, const double* sent, int k) {
  const int nv = c_.nv;
  const double dt = c_.control_dt;
  Vec tau(nv), a(nv), g(nv), next(c_.nq);
  for (int j = 0; j < k; ++j) {
    tau = ConstMap(sent + static_cast<std::ptrdiff_t>(j) * nv, nv);
    if (c_.gravity_from_robot) {  // the robot adds g(q) to what it is sent
      dyn_.gravity(q.data(), g);
      tau += g;
    }
    dyn_.forward(q.data(), v.data(), tau, a);
    dyn_.integrate(q, (v + 0.5 * dt * a) * dt, next);
    q = next;
    v = v + dt * a;
  }
}

bool Step::torque(const double* q, const double* v, const double* tau, const double* applied, double* out) {
  const int nv = c_.nv;
  vel_ = v;
  filtering_ = false;
  has_offset_ = c_.gravity_from_robot;
  command_ = ConstMap(tau, nv);
  if (has_offset_) {  // Shield._inputs
    dyn_.gravity(q, offset_);
    command_ += offset_;
  }
  const bool box = c_.rate_limited;
  if (box) {  // Shield._rate_box
    if (applied != nullptr) {
      last_in_ = ConstMap(applied, nv);
    } else if (has_last_) {
      last_in_ = last_;
    } else {
      return false;  // no history: the Python step raises
    }
    held_ = has_offset_ ? Vec(last_in_ + offset_) : last_in_;
    for (int i = 0; i < nv; ++i) {
      const double lo = std::max(box_lo_[i], held_[i] - rate_step_[i]);
      const double hi = std::min(box_hi_[i], held_[i] + rate_step_[i]);
      if (lo > hi) {
        const double back = held_[i] + clamp(clamp(held_[i], box_lo_[i], box_hi_[i]) - held_[i], -rate_step_[i],
                                             rate_step_[i]);
        lower_[i] = upper_[i] = back;
      } else {
        lower_[i] = lo;
        upper_[i] = hi;
      }
    }
  } else {
    lower_ = box_lo_;
    upper_ = box_hi_;
  }
  // Shield._filtered: a filter gain below 1 needs a rate limit, so a history
  if (c_.filter_gain != 1.0) {
    for (int i = 0; i < nv; ++i) ta_[i] = held_[i] + c_.filter_gain * (command_[i] - held_[i]);
  } else {
    ta_ = command_;
  }
  double deepest = -kInf;
  for (int k = 0; k < nl_; ++k) {  // BarrierTerms.depth
    ql_[k] = q[c_.q_limited[k]];
    sig_[k] = (std::abs(ql_[k] - c_.center[k]) - c_.inner[k]) / c_.band[k];
    deepest = std::max(deepest, sig_[k]);
  }
  has_free_ = envelope_e_ != 0.0;  // Shield._free
  if (has_free_) dyn_.forward(q, v, zeros_, free_);
  gathered_ = false;
  has_minv_ = box && c_.govern_velocity;
  if (has_minv_) dyn_.inverse_mass(q, minv_);
  maps_ = deepest > 0.0;  // in a band: the maps act
  bool done = false;
  if (!maps_) {
    done = transparent(q, v);
    if (done && c_.filter_gain != 1.0 && tau_ == ta_) {  // the nominal command itself gives it
      last_ = has_offset_ ? Vec(tau_ - offset_) : tau_;
      has_last_ = true;
      Eigen::Map<Vec>(out, nv) = has_offset_ ? Vec(command_ - offset_) : command_;
      return true;
    }
  }
  if (!done && !shielded(q, v)) return false;
  // Shield._sent
  result_ = has_offset_ ? Vec(tau_ - offset_) : tau_;
  if (box) {
    last_ = result_;
    has_last_ = true;
    if (c_.filter_gain != 1.0) result_ = last_in_ + (result_ - last_in_) / c_.filter_gain;
  }
  Eigen::Map<Vec>(out, nv) = result_;
  filtered += filtering_;
  return true;
}

// Shield._transparent: outside every band, the nominal torque (saturated) where nothing
// needs shielding; false where the whole step decides.
bool Step::transparent(const double* q, const double* v) {
  const int nv = c_.nv;
  for (int i = 0; i < nv; ++i) tau_[i] = c_.clip ? std::min(std::max(ta_[i], -c_.effort[i]), c_.effort[i]) : ta_[i];
  const bool box = c_.rate_limited;
  if (box) {
    for (int i = 0; i < nv; ++i) {
      if (tau_[i] < lower_[i] || tau_[i] > upper_[i]) return false;
    }
  }
  if (box && c_.govern_velocity) {
    dyn_.forward(q, v, tau_, a_);
    configuration_jerk();
    return holds(a_);
  }
  if (!c_.govern_velocity || c_.velocity_rows.empty()) return true;
  bool near = false;
  for (int j : c_.velocity_rows) {
    if (std::abs(v[j]) + c_.acceleration_bound[j] * c_.control_dt > c_.speed_limit[j]) near = true;
  }
  if (!near) return true;
  dyn_.forward(q, v, tau_, a_);
  for (int j : c_.velocity_rows) {
    if (!(std::abs(v[j] + a_[j] * c_.control_dt) <= c_.speed_limit[j])) return false;
  }
  return true;
}

// Envelope.configuration_jerk
void Step::configuration_jerk() {
  for (int k = 0; k < nl_; ++k) {
    const int i = c_.limited[k];
    const double own = c_.brake_jerk[i] * c_.inertia[k] * minv_(i, i);
    jerk_[k] = std::max(c_.brake_jerk[i], own * (CONFIGURATION_JERK_SHARE / JERK_SHARE));
  }
}

// Envelope.holds
bool Step::holds(const Vec& a) const {
  if (envelope_e_ != 0.0 && has_free_) {
    const double e = envelope_e_;
    for (double h : {1.0 - e, 1.0 + e}) {
      Vec ah = free_ + (a - free_) / h;
      if (!holds_on(ah)) return false;
    }
    return true;
  }
  return holds_on(a);
}

// Envelope._holds
bool Step::holds_on(const Vec& a) const {
  const double dt = c_.control_dt;
  const double* v = vel_;
  for (int k = 0; k < nl_; ++k) {
    const int i = c_.limited[k];
    const double d = c_.halfrange[k] - std::abs(ql_[k] - c_.center[k]);
    const double sg = ql_[k] > c_.center[k] ? 1.0 : -1.0;
    const double al = sg * a[i];
    const double vn = sg * v[i] + al * dt;
    double s, ds_v, ds_a;
    stopping_distance(vn, al, c_.brake_acceleration[k], jerk_[k], s, ds_v, ds_a);
    if (s + vn * dt > BRAKING_WATCH * d) return false;
  }
  for (int j : c_.velocity_rows) {
    const double vnext = v[j] + a[j] * dt;
    const double over = std::max(a[j] * sign(vnext), 0.0);
    if (!(std::abs(vnext) + over * over / (2.0 * c_.brake_jerk[j]) <= c_.speed_limit[j])) return false;
  }
  return true;
}

// Shield._gather_rate, for limited DoF k
double Step::gather(int k, const double* q, const double* v) {
  const double e = c_.inertia_error;
  if (e == 0.0) return c_.brake_acceleration[k];
  if (!gathered_) {
    if (has_free_) {
      gather_free_ = free_;
    } else {
      dyn_.forward(q, v, zeros_, gather_free_);
    }
    gathered_ = true;
  }
  const double af = gather_free_[c_.limited[k]];
  const double toward = ql_[k] > c_.center[k] ? af : -af;
  return c_.brake_acceleration[k] + e * std::abs(c_.brake_acceleration[k] + toward);
}

// Shield._shielded without the filter: false where the filter must decide.
bool Step::shielded(const double* q, const double* v) {
  const int nv = c_.nv;
  const bool maps = maps_;
  if (maps) {  // BarrierTerms.slopes
    for (int k = 0; k < nl_; ++k) {
      double p1, p2;
      band_slopes(sig_[k], p1, p2);
      f1_[k] = c_.strength[k] * sign(ql_[k] - c_.center[k]) * p1;
      f2_[k] = c_.strength[k] * p2 / c_.band[k];
    }
  }
  if (c_.outside_raise) {  // Shield._check_outside: the Python step raises
    for (int k = 0; k < nl_; ++k) {
      if (sig_[k] >= 1.0 + c_.margin[k] / c_.band[k]) return false;
    }
  }
  // Shield._input
  for (int i = 0; i < nv; ++i) tau_[i] = c_.clip ? std::min(std::max(ta_[i], -c_.effort[i]), c_.effort[i]) : ta_[i];
  if (maps) {
    for (int k = 0; k < nl_; ++k) {
      const int i = c_.limited[k];
      tau_[i] -= c_.damping[k] * smoothstep(sig_[k]) * (c_.inertia[k] + f1_[k] * f1_[k]) * v[i];
    }
    // ClosedLoop.fast
    rhs_ = tau_;
    for (int k = 0; k < nl_; ++k) {
      const int i = c_.limited[k];
      vsq_[k] = v[i] * v[i];
      rhs_[i] -= f1_[k] * f2_[k] * vsq_[k];
      extra_[k] = f1_[k] * f1_[k];
    }
    dyn_.forward_raised(q, v, rhs_, c_.limited, extra_, a_);
    for (int k = 0; k < nl_; ++k) {
      const int i = c_.limited[k];
      tau_[i] -= f1_[k] * (f1_[k] * a_[i] + f2_[k] * vsq_[k]);
    }
  } else {
    dyn_.forward(q, v, tau_, a_);
  }
  // Shield._shielded: the rows are linearised where the torque can be, inside the rate's box
  bool outside = false;
  if (c_.rate_limited) {
    for (int i = 0; i < nv; ++i) outside = outside || tau_[i] < lower_[i] || tau_[i] > upper_[i];
  } else if (c_.clip) {
    for (int i = 0; i < nv; ++i) outside = outside || std::abs(tau_[i]) > c_.effort[i];
  }
  if (outside && c_.rate_limited) {
    Vec clamped = tau_;
    clamp_out(clamped);
    dyn_.forward(q, v, clamped, a_rows_);
  } else {
    a_rows_ = a_;
  }
  if (c_.rate_limited && c_.govern_velocity) configuration_jerk();
  build_rows(q, v, a_rows_);
  if (outside || !rows_hold(v)) {
    if (!filter(q, v)) return false;
    filtering_ = true;
  }
  if (c_.rate_limited || c_.clip) clamp_out(tau_);
  return true;
}

// Envelope.rows: position_bounds, _braking_bounds, the velocity rows and robust, linearised at
// the acceleration a_rows.
void Step::build_rows(const double* q, const double* v, const Vec& a_rows) {
  const double dt = c_.control_dt;
  const bool maps = maps_;
  Rows& r = rows_;
  r.clear();
  const int most = nl_ + static_cast<int>(c_.velocity_rows.size());
  r.lo.resize(most);
  r.hi.resize(most);
  r.weight.resize(most);
  r.unit.resize(most);
  int n = 0;
  for (int k = 0; k < nl_; ++k) {
    const int i = c_.limited[k];
    double lo = -kInf, hi = kInf;
    const bool upper_side = ql_[k] > c_.center[k];
    if (maps) {  // Envelope.position_bounds
      const double m = c_.inertia[k];
      double toward = c_.reference_speed[k] * std::sqrt(m / (m + f1_[k] * f1_[k]));
      const bool out = sig_[k] >= SIGMA_MAX;
      double hard = 0.5 * std::max(1.0 - sig_[k], 0.0) * c_.band[k] / dt;
      if (out) {
        const double excess = (sig_[k] - SIGMA_MAX) * c_.band[k];
        toward = -std::min(c_.recovery_speed[k], excess * c_.recovery_speed[k] / c_.recovery_ramp[k]);
        hard = kInf;
      }
      const double speed_out = upper_side ? v[i] : -v[i];
      double bound = std::min(decayed(toward, speed_out, true), hard);
      if (out && speed_out <= 0.0) bound = std::max(bound, speed_out - gather(k, q, v) * dt);
      if (!c_.govern_velocity) {
        if (!out) bound = kInf;
      } else if (!(sig_[k] > 0.0)) {
        bound = kInf;
      }
      if (upper_side) {
        hi = bound;
      } else {
        lo = -bound;
      }
    }
    if (c_.rate_limited && c_.govern_velocity) {  // Envelope._braking_bounds
      const double d = c_.halfrange[k] - std::abs(ql_[k] - c_.center[k]);
      const double sg = upper_side ? 1.0 : -1.0;
      const double an = sg * a_rows[i];
      const double vn = sg * v[i] + an * dt;
      double s, ds_v, ds_a;
      stopping_distance(vn, an, c_.brake_acceleration[k], jerk_[k], s, ds_v, ds_a);
      if (s + vn * dt > BRAKING_WATCH * d && sig_[k] < SIGMA_MAX) {
        const double bound = braking_speed_bound(vn, an, d, c_.brake_acceleration[k], jerk_[k], dt);
        if (upper_side) {
          hi = std::min(hi, bound);
        } else {
          lo = std::max(lo, -bound);
        }
      }
    }
    if (std::isfinite(lo) || std::isfinite(hi)) {
      r.dof.push_back(i);
      r.lo[n] = lo;
      r.hi[n] = hi;
      r.weight[n] = POSITION_WEIGHT;
      r.unit[n] = c_.reference_speed[k];
      r.recovering.push_back(sig_[k] >= SIGMA_MAX);
      ++n;
    }
  }
  r.positions = n;
  if (c_.govern_velocity) {
    for (int j : c_.velocity_rows) {
      const double cap = c_.speed_limit[j];
      double lo, hi;
      if (!c_.rate_limited) {
        lo = decayed(-cap, v[j], false);
        hi = decayed(cap, v[j], true);
      } else {
        const double jerk = c_.brake_jerk[j];
        hi = std::min(decayed(cap, v[j], true), governed_speed_bound(v[j], cap, jerk, dt));
        lo = -std::min(decayed(cap, -v[j], true), governed_speed_bound(-v[j], cap, jerk, dt));
      }
      r.dof.push_back(j);
      r.lo[n] = lo;
      r.hi[n] = hi;
      r.weight[n] = c_.rate_limited ? POSITION_WEIGHT : VELOCITY_WEIGHT;
      r.unit[n] = cap;
      r.recovering.push_back(false);
      ++n;
    }
  }
  r.lo.conservativeResize(n);
  r.hi.conservativeResize(n);
  r.weight.conservativeResize(n);
  r.unit.conservativeResize(n);
  const double e = envelope_e_;
  if (e != 0.0 && has_free_) {  // Envelope.robust
    for (int k = 0; k < n; ++k) {
      const int dof = r.dof[k];
      const double vf = v[dof] + free_[dof] * dt;
      const double up = r.hi[k] - vf, down = r.lo[k] - vf;
      if (std::isfinite(r.hi[k])) r.hi[k] = vf + up * (up >= 0.0 ? 1.0 - e : 1.0 + e);
      if (std::isfinite(r.lo[k])) r.lo[k] = vf + down * (down <= 0.0 ? 1.0 - e : 1.0 + e);
    }
  }
}

// Whether the next-step speeds v + a dt keep every row.
bool Step::rows_hold(const double* v) const {
  for (std::size_t k = 0; k < rows_.dof.size(); ++k) {
    const int dof = rows_.dof[k];
    const double vn = v[dof] + a_[dof] * c_.control_dt;
    if (vn > rows_.hi[k] || vn < rows_.lo[k]) return false;
  }
  return true;
}

}  // namespace jointshield
