// The shield's step compiled: jointshield.shield.Shield.torque for a banded barrier, the filter
// (its quadratic programs solved with eiquadprog) included. Where the input is not a finite
// float vector, or outside="raise" finds a joint past its limit, or eiquadprog stops short (the
// Python step then solves by bounded least squares), torque() returns false and changes
// nothing, and the Python step, the reference, takes that call.
#pragma once

#include <vector>

#include "dynamics.hpp"

namespace jointshield {

// What the step is sized from: the attributes of the Python shield it mirrors, per DoF
// ``(nv,)`` or per limited DoF ``(n_limited,)`` as marked.
struct Config {
  int nq = 0;
  int nv = 0;
  std::vector<int> limited;    // the limited DoFs' velocity indices
  std::vector<int> q_limited;  // their configuration indices
  Vec effort;                  // (nv,) effort limits
  bool clip = true;
  bool rate_limited = false;
  double filter_gain = 1.0;
  bool gravity_from_robot = false;
  bool outside_raise = false;
  Vec margin;                  // (n_limited,)
  // the barrier terms (n_limited,)
  Vec center, inner, band, strength;
  // the input forces, the gather rate and the rate-limited brake's deceleration (n_limited,)
  Vec damping, inertia, brake_acceleration;
  double inertia_error = 0.0;
  // the envelope
  Vec reference_speed, recovery_speed, recovery_ramp;  // (n_limited,)
  Vec speed_limit;                                      // (nv,)
  std::vector<int> velocity_rows;
  double control_dt = 1e-3;
  bool govern_velocity = true;
  // the rate-limited brake (with a rate limit)
  Vec brake_jerk;          // (nv,)
  Vec halfrange;           // (n_limited,) of the held range
  Vec acceleration_bound;  // (nv,)
  // the rate box, the recovery caps and the lookahead
  Vec torque_rate;       // (nv,) the torque rates [N·m/s], inf where none
  double horizon = 0.0;  // the lookahead's horizon [s] (0: none)
};

// envelope.Rows
struct Rows {
  std::vector<int> dof;
  Vec lo, hi, weight, unit;
  int positions = 0;
  std::vector<char> recovering;
  void clear() {
    dof.clear();
    positions = 0;
    recovering.clear();
  }
};

// filter._daqp's problem, solved by eiquadprog: min sum H_k x_k^2 within bl <= x <= bu (the first
// `bounded` entries of bl, bu) and bl <= A x <= bu (the rest); false where it stops short.
bool solve_qp(const Vec& H, const Mat& A, const Vec& bu, const Vec& bl, int bounded, Vec& x);

class Step {
 public:
  Step(const Config& config, const Dynamics& dynamics);
  Step(const Step& other) = default;

  // The torque to send for one control step into `out` (nv); `applied` may be null. Returns
  // false, changing nothing, where the Python step must take the call.
  bool torque(const double* q, const double* v, const double* tau, const double* applied, double* out);

  // Shield.predict: (q, v) after the `k` torques at `sent` (k rows of nv, oldest first), each
  // held for one control period, by the model.
  void predict(Vec& q, Vec& v, const double* sent, int k);

  // The torque history (the one applied now), or none.
  bool has_last() const { return has_last_; }
  const Vec& last() const { return last_; }
  void set_last(const double* value);
  void clear_last() { has_last_ = false; }

  // How many torque() calls it answered, and how many it handed to the Python step.
  long answered = 0;
  long handed_off = 0;
  // How many of the answered calls the filter decided.
  long filtered = 0;

  const Config& config() const { return c_; }

 private:
  bool transparent(const double* q, const double* v);
  bool shielded(const double* q, const double* v);
  bool holds(const Vec& a) const;
  bool holds_on(const Vec& a) const;
  void configuration_jerk();
  double gather(int k, const double* q, const double* v);
  void build_rows(const double* q, const double* v, const Vec& a_rows);
  bool rows_hold(const double* v) const;
  void clamp_out(Vec& x) const;
  // filter.cpp
  bool filter(const double* q, const double* v);
  void own_first(const Vec& vn, Vec& tau0, std::vector<char>& fixed);
  bool ramped(const double* v, const Vec& a0, const Vec& tau0, const std::vector<int>& free, const Mat& A,
              const Vec& H, const Vec& bu, const Vec& bl, Vec& x);
  void lookahead_stops(const double* v, const Vec& a1, const Vec& a2, Vec& stop, Vec& s_v, Vec& s_a) const;

  Config c_;
  Dynamics dyn_;
  int nl_;
  Vec box_lo_, box_hi_;  // the torques allowed without a rate limit
  Vec rate_step_;        // torque_rate * control_dt
  Vec scale_;            // the effort limits, 1 where none
  double envelope_e_;    // the envelope's inertia error: the shield's under a rate limit, else 0
  bool has_last_ = false;
  Vec last_;
  // per-call scratch
  const double* vel_ = nullptr;
  bool has_offset_ = false, has_free_ = false, has_minv_ = false, gathered_ = false, maps_ = false, filtering_ = false;
  Vec offset_, command_, ta_, last_in_, held_, lower_, upper_;
  Vec ql_, sig_, f1_, f2_, free_, gather_free_, jerk_, tau_, a_, rhs_, extra_, zeros_, result_, vsq_;
  Mat minv_;
  Rows rows_;
  Vec a_rows_, held_a_, gather_rate_, lk_sign_, lk_d_, lk_trust_;
  std::vector<char> own_hit_;
};

}  // namespace jointshield
