// The shield's constants (jointshield.shield.parameters) and its elementwise formulas, shared by
// the compiled step's files.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

namespace jointshield {
namespace kernels {

constexpr double kInf = std::numeric_limits<double>::infinity();
// jointshield.shield.parameters
constexpr double SIGMA_MAX = 1.0 - 1e-3;
constexpr double GOVERNOR_DECAY = 0.5;
constexpr double BRAKING_WATCH = 0.5;
constexpr double JERK_SHARE = 0.25;
constexpr double CONFIGURATION_JERK_SHARE = 0.0625;
constexpr double POSITION_WEIGHT = 1e6;
constexpr double VELOCITY_WEIGHT = 1e4;
constexpr double GATHER_HEADROOM = 2.0;
constexpr double UNREACHABLE_SHARE = 0.1;
constexpr double RAMP_END_WEIGHT = 0.1;
constexpr int LOOKAHEAD_PASSES = 3;
// a bound at least this large is no bound (DAQP's infinity)
constexpr double NO_BOUND = 1e30;

inline double sign(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }

inline double clamp(double x, double lo, double hi) { return std::min(std::max(x, lo), hi); }

// barriers.band_slopes at a depth clipped to [0, SIGMA_MAX]
inline void band_slopes(double sigma, double& p1, double& p2) {
  const double x = std::max(std::min(sigma, SIGMA_MAX), 0.0);
  const double r = 1.0 - x;
  const double quad = 1.0 + x * (2.0 + 3.0 * x);
  const double root = std::sqrt(4.0 - 3.0 * x);
  const double sq = std::sqrt(x);
  const double sqq = std::sqrt(quad);
  p1 = x * sq * root / (r * sqq);
  p2 = 6.0 * sq / (r * r * quad * sqq * root);
}

// shield._smoothstep
inline double smoothstep(double x) {
  x = clamp(x, 0.0, 1.0);
  return x * x * x * (10.0 + x * (-15.0 + 6.0 * x));
}

// envelope.decayed
inline double decayed(double bound, double v, bool upper) {
  if (upper) return bound + GOVERNOR_DECAY * std::max(v - bound, 0.0);
  return bound + GOVERNOR_DECAY * std::min(v - bound, 0.0);
}

// braking.stopping_distance, one element
inline void stopping_distance(double v, double a, double A, double J, double& s, double& ds_v, double& ds_a) {
  if (!std::isfinite(J)) {  // an unlimited rate brakes at -A at once
    const double v_out = std::max(v, 0.0);
    s = v_out * v_out / (2.0 * A);
    ds_v = v_out / A;
    ds_a = 0.0;
    return;
  }
  const double t1 = std::max((a + A) / J, 0.0);
  const double disc = a * a + 2.0 * J * v;
  const double tp = disc >= 0.0 ? (a + std::sqrt(std::max(disc, 0.0))) / J : -kInf;
  const double half_a = 0.5 * a;
  const double v1 = v + a * t1 - 0.5 * J * t1 * t1;
  const double x1 = t1 * (v + t1 * (half_a - J * t1 / 6.0));
  const double tps = std::max(tp, 0.0);
  const double xp = tps * (v + tps * (half_a - J * tps / 6.0));
  const bool ramp = tp > t1;
  const double v1_out = std::max(v1, 0.0);
  s = ramp ? x1 + v1_out * v1_out / (2.0 * A) : xp;
  ds_v = ramp ? t1 + v1_out / A : tps;
  ds_a = ramp ? 0.5 * t1 * t1 + v1_out / J * std::max(1.0 + a / A, 0.0) : 0.5 * tps * tps;
  if (tp <= 0.0 || s <= 0.0) s = ds_v = ds_a = 0.0;
}

// braking.braking_speed_bound, one element
inline double braking_speed_bound(double v_next, double a_next, double d, double A, double J, double dt) {
  double s, ds_v, ds_a;
  stopping_distance(v_next, a_next, A, J, s, ds_v, ds_a);
  const double slope = ds_v + ds_a / dt + dt;
  return v_next + (d - s - v_next * dt) / slope;
}

// braking.governed_speed_bound, one element
inline double governed_speed_bound(double v, double vmax, double J, double dt) {
  const double room = std::max(vmax - v, 0.0);
  const double step = std::isfinite(J) ? J * (std::sqrt(dt * dt + 2.0 * room / J) - dt) : room / dt;
  return v <= vmax ? v + dt * step : kInf;
}


}  // namespace kernels
}  // namespace jointshield
