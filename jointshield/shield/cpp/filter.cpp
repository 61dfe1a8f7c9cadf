// The filter compiled: jointshield.shield.filter (own_first, filter_torque, _ramped, _with_rows)
// and jointshield.shield.lookahead, with each quadratic program solved by eiquadprog where the
// Python step uses DAQP. Both solve the same strictly convex problem exactly (active-set
// methods), so they agree to rounding.
#include <eiquadprog/eiquadprog-fast.hpp>

#include "kernels.hpp"
#include "step.hpp"

namespace jointshield {

using namespace kernels;  // NOLINT

bool solve_qp(const Vec& H, const Mat& A, const Vec& bu, const Vec& bl, int bounded, Vec& x) {
  // In y = sqrt(H) x the cost is |y|^2, and each constraint row is scaled to unit length:
  // eiquadprog's stopping test scales with the Hessian's trace and the constraints' size, so
  // the problem as posed (weights up to 1e6) would stop up to 1e-4 short of feasible.
  const int nx = static_cast<int>(H.size());
  const int m = static_cast<int>(A.rows());
  const Vec root = H.cwiseSqrt();
  int neq = 0, nin = 0;
  auto count = [&](double lo, double hi) {
    if (lo == hi) {
      ++neq;
    } else {
      nin += (hi < NO_BOUND) + (lo > -NO_BOUND);
    }
  };
  for (int i = 0; i < bounded; ++i) count(bl[i], bu[i]);
  for (int j = 0; j < m; ++j) count(bl[bounded + j], bu[bounded + j]);
  Mat CE = Mat::Zero(neq, nx), CI = Mat::Zero(nin, nx);
  Vec ce0(neq), ci0(nin);
  int e = 0, c = 0;
  Eigen::RowVectorXd row(nx);
  auto add = [&](double lo, double hi) {  // the constraint lo <= row y <= hi, row = coefficients / sqrt(H)
    const double norm = row.norm();
    if (!(norm > 0.0)) return;  // no variable in it: nothing to hold
    row /= norm;
    if (lo == hi) {  // held at one value: an equality, not two opposite inequalities
      CE.row(e) = row;
      ce0[e++] = -lo / norm;
      return;
    }
    if (hi < NO_BOUND) {
      CI.row(c) = -row;
      ci0[c++] = hi / norm;
    }
    if (lo > -NO_BOUND) {
      CI.row(c) = row;
      ci0[c++] = -lo / norm;
    }
  };
  for (int i = 0; i < bounded; ++i) {
    row.setZero();
    row[i] = 1.0 / root[i];
    add(bl[i], bu[i]);
  }
  for (int j = 0; j < m; ++j) {
    row = A.row(j).cwiseQuotient(root.transpose());
    add(bl[bounded + j], bu[bounded + j]);
  }
  CE.conservativeResize(e, nx);
  ce0.conservativeResize(e);
  CI.conservativeResize(c, nx);
  ci0.conservativeResize(c);
  eiquadprog::solvers::EiquadprogFast qp;
  qp.reset(nx, e, c);
  // the Hessian is the identity: its Cholesky factor's inverse too, given rather than computed
  qp.m_J.setIdentity(nx, nx);
  qp.is_inverse_provided_ = true;
  const Mat hess = Mat::Identity(nx, nx);
  Vec y(nx);
  const auto status = qp.solve_quadprog(hess, Vec::Zero(nx), CE, ce0, CI, ci0, y);
  x = y.cwiseQuotient(root);
  return status == eiquadprog::solvers::EIQUADPROG_FAST_OPTIMAL && x.allFinite();
}

// lookahead._stops for one plant: per limited DoF (0 where not active) the displacement toward
// the near limit at the horizon plus the stopping distance from there, and its gradient.
void Step::lookahead_stops(const double* v, const Vec& a1, const Vec& a2, Vec& stop, Vec& s_v, Vec& s_a) const {
  const double dt = c_.control_dt, T = c_.horizon, s = T - dt;
  const double c1 = 0.5 * dt * dt + dt * s + s * s / 3.0, c2 = s * s / 6.0, e1 = dt + 0.5 * s, e2 = 0.5 * s;
  stop.setZero(nl_);
  s_v.setZero(nl_);
  s_a.setZero(nl_);
  for (int k = 0; k < nl_; ++k) {
    if (!(sig_[k] < SIGMA_MAX)) continue;
    const int i = c_.limited[k];
    const double sg = lk_sign_[k];
    const double xt = sg * (v[i] * T + c1 * a1[i] + c2 * a2[i]);
    const double vt = sg * (v[i] + e1 * a1[i] + e2 * a2[i]);
    double sd, dv, da;
    stopping_distance(vt, sg * a2[i], c_.brake_acceleration[k], jerk_[k], sd, dv, da);
    stop[k] = xt + sd;
    s_v[k] = dv;
    s_a[k] = da;
  }
}

// Shield._shielded's filter call: the recovery, the lookahead and filter.filter_torque; false
// where the solver stops short (the Python step then solves by bounded least squares).
bool Step::filter(const double* q, const double* v) {
  const int nv = c_.nv;
  const double dt = c_.control_dt;
  const bool box = c_.rate_limited;
  if (!has_minv_) {
    dyn_.inverse_mass(q, minv_);
    has_minv_ = true;
  }
  if (box) {  // Shield._recovery
    gather_rate_ = Vec::Constant(nv, kInf);
    for (int k = 0; k < nl_; ++k) gather_rate_[c_.limited[k]] = gather(k, q, v);
    held_a_ = a_ + minv_ * (held_ - tau_);
  }
  // Envelope.lookahead
  const bool ahead = box && c_.govern_velocity && c_.horizon > dt;
  if (ahead) {
    lk_sign_.resize(nl_);
    lk_d_.resize(nl_);
    lk_trust_.resize(nl_);
    for (int k = 0; k < nl_; ++k) {
      const int i = c_.limited[k];
      lk_d_[k] = c_.halfrange[k] - std::abs(ql_[k] - c_.center[k]);
      lk_sign_[k] = ql_[k] > c_.center[k] ? 1.0 : -1.0;
      lk_trust_[k] = std::min(1.0, 1.0 / (c_.inertia[k] * minv_(i, i)));
    }
  }
  // filter.filter_torque
  const int r = static_cast<int>(rows_.dof.size());
  Vec tau0 = tau_;
  clamp_out(tau0);
  Vec a0 = a_ + minv_ * (tau0 - tau_);
  std::vector<char> fixed(nv, 0);
  Vec weight = rows_.weight;
  if (box) {  // filter.own_first
    Vec vn(r);
    for (int k = 0; k < r; ++k) vn[k] = v[rows_.dof[k]] + a0[rows_.dof[k]] * dt;
    Vec first_tau = tau0;
    own_first(vn, first_tau, fixed);
    for (int k = 0; k < r; ++k) weight[k] = rows_.weight[k] * (own_hit_[k] ? UNREACHABLE_SHARE : 1.0);
    a0 += minv_ * (first_tau - tau0);
    tau0 = first_tau;
  }
  std::vector<int> free;
  for (int i = 0; i < nv; ++i) {
    if (!fixed[i]) free.push_back(i);
  }
  const int n = static_cast<int>(free.size());
  Mat A = Mat::Zero(r, n + r);
  Vec H(n + r), bu(n + r), bl(n + r);
  bool crossed = false;
  for (int j = 0; j < n; ++j) {
    const int i = free[j];
    H[j] = 1.0;
    bu[j] = (upper_[i] - tau0[i]) / scale_[i];
    bl[j] = (lower_[i] - tau0[i]) / scale_[i];
  }
  for (int k = 0; k < r; ++k) {
    const int d = rows_.dof[k];
    for (int j = 0; j < n; ++j) A(k, j) = (dt / rows_.unit[k]) * minv_(d, free[j]) * scale_[free[j]];
    A(k, n + k) = -1.0;
    H[n + k] = weight[k];
    const double vn = v[d] + a0[d] * dt;
    const bool cross = rows_.lo[k] > rows_.hi[k];
    crossed = crossed || cross;
    const double mid = 0.5 * (rows_.lo[k] + rows_.hi[k]);
    bu[n + k] = ((cross ? mid : rows_.hi[k]) - vn) / rows_.unit[k];
    bl[n + k] = ((cross ? mid : rows_.lo[k]) - vn) / rows_.unit[k];
  }
  Vec x;
  const bool ok = (!ahead || crossed) ? solve_qp(H, A, bu, bl, n, x) : ramped(v, a0, tau0, free, A, H, bu, bl, x);
  if (!ok) return false;
  Vec dtau = Vec::Zero(nv);
  for (int j = 0; j < n; ++j) dtau[free[j]] = scale_[free[j]] * x[j];
  tau_ = tau0 + dtau;
  a_ = a0 + minv_ * dtau;
  return true;
}

// filter.own_first (with its Recovery under a rate limit): the torque `tau` with the joints it
// fixes at their bound, which DoFs, and in own_hit_ the rows it gives up on.
void Step::own_first(const Vec& vn, Vec& tau, std::vector<char>& fixed) {
  const int r = static_cast<int>(rows_.dof.size());
  const double dt = c_.control_dt;
  own_hit_.assign(r, 0);
  std::vector<char> down(r), up(r);
  Vec push(r), m(r);
  for (int k = 0; k < r; ++k) {
    const int d = rows_.dof[k];
    m[k] = minv_(d, d);
    const double gain = m[k] * dt;
    const bool first = k < rows_.positions || std::abs(vn[k]) > rows_.unit[k];
    bool dn = first && rows_.hi[k] < vn[k] + gain * (lower_[d] - tau[d]);
    bool u = first && rows_.lo[k] > vn[k] + gain * (upper_[d] - tau[d]);
    const bool both = dn && u;  // crossed bounds: brake toward zero speed
    dn = dn && !(both && vn[k] < 0.0);
    u = u && !(both && vn[k] >= 0.0);
    down[k] = dn;
    up[k] = u;
    push[k] = dn ? lower_[d] : upper_[d];
    if (rows_.recovering[k] && (dn || u)) {  // a recovering joint's push is capped
      const double vd = vel_[d];
      const bool back = (dn && vd < 0.0) || (u && vd > 0.0);
      const double gathered = GATHER_HEADROOM * gather_rate_[d];
      double want = gathered;
      if (!back) {  // filter._turning
        const double room = std::max(c_.speed_limit[d] - (dn ? -vd : vd), 0.0);
        const double jerk = JERK_SHARE * c_.torque_rate[d] * m[k];
        want = std::max(gathered, std::sqrt(2.0 * (room > 0.0 ? jerk * room : 0.0)));
      }
      if (dn) want = -want;
      const double cap = held_[d] + (want - held_a_[d]) / m[k];
      push[k] = clamp(cap, lower_[d], upper_[d]);
    }
  }
  for (int k = r - 1; k >= 0; --k) {  // the first row of a DoF decides
    if (down[k] || up[k]) {
      tau[rows_.dof[k]] = push[k];
      fixed[rows_.dof[k]] = 1;
      own_hit_[k] = 1;
    }
  }
}

// filter._ramped, with lookahead.lookahead_rows, lookahead_reach and filter._with_rows.
bool Step::ramped(const double* v, const Vec& a0, const Vec& tau0, const std::vector<int>& free, const Mat& A,
                  const Vec& H, const Vec& bu, const Vec& bl, Vec& x) {
  const int nv = c_.nv, n = static_cast<int>(free.size()), r = static_cast<int>(A.rows());
  const double dt = c_.control_dt, T = c_.horizon, s = T - dt;
  const double c1 = 0.5 * dt * dt + dt * s + s * s / 3.0, c2 = s * s / 6.0, e1 = dt + 0.5 * s, e2 = 0.5 * s;
  const double e = envelope_e_;
  std::vector<double> plants = (e != 0.0 && has_free_) ? std::vector<double>{1.0 - e, 1.0 + e}
                                                       : std::vector<double>{1.0};
  const Vec af = has_free_ ? free_ : Vec::Zero(nv);
  auto plant = [&](const Vec& a, double h) -> Vec { return af + (a - af) / h; };
  // lookahead.lookahead_rows: every active DoF's rows at the candidate, once (every DoF
  // watched), over ((tau1 - tau0)[free], tau2 - tau0) per effort limit
  std::vector<Eigen::RowVectorXd> rows;
  std::vector<double> bound, unit;
  std::vector<int> row_dof;
  std::vector<char> near;
  Vec stop, s_v, s_a;
  for (double h : plants) {
    const Vec ap = plant(a0, h);
    lookahead_stops(v, ap, ap, stop, s_v, s_a);
    for (int k = 0; k < nl_; ++k) {
      if (!(sig_[k] < SIGMA_MAX)) continue;
      const int i = c_.limited[k];
      const Eigen::RowVectorXd g = (minv_.row(i) / h) * lk_sign_[k];
      Eigen::RowVectorXd g1 = (c1 + s_v[k] * e1) * g, g2 = (c2 + s_v[k] * e2 + s_a[k]) * g;
      const double kappa = lk_trust_[k];
      g1 = g1 + (1.0 - kappa) * g2;
      g2 = kappa * g2;
      Eigen::RowVectorXd row(n + nv);
      for (int j = 0; j < n; ++j) row[j] = g1[free[j]] * scale_[free[j]];
      for (int j = 0; j < nv; ++j) row[n + j] = g2[j] * scale_[j];
      rows.push_back(row);
      bound.push_back(lk_d_[k] - stop[k]);
      unit.push_back(c_.reference_speed[k] * T);
      row_dof.push_back(i);
      near.push_back(stop[k] > BRAKING_WATCH * lk_d_[k]);
    }
  }
  auto reach = [&](const Vec& a1, const Vec& a2, std::vector<char>& out) {  // lookahead.lookahead_reach
    out.assign(nv, 0);
    for (double h : plants) {
      lookahead_stops(v, plant(a1, h), plant(a2, h), stop, s_v, s_a);
      for (int k = 0; k < nl_; ++k) {
        if (sig_[k] < SIGMA_MAX && stop[k] > BRAKING_WATCH * lk_d_[k]) out[c_.limited[k]] = 1;
      }
    }
  };
  std::vector<char> watched(nv, 0), reached;
  bool have = false;
  Vec y;
  for (int pass = 0; pass < LOOKAHEAD_PASSES; ++pass) {
    std::vector<int> keep;
    for (std::size_t q = 0; q < row_dof.size(); ++q) {
      if (near[q] || watched[row_dof[q]]) keep.push_back(static_cast<int>(q));
    }
    const int r2 = static_cast<int>(keep.size());
    bool ok;
    if (r2 == 0) {
      ok = solve_qp(H, A, bu, bl, n, y);
    } else {  // filter._with_rows
      const int z = n + nv, N = z + r + r2, M = nv + r + r2;
      Mat big = Mat::Zero(M, N);
      for (int i = 0; i < nv; ++i) big(i, n + i) = scale_[i];
      for (int j = 0; j < n; ++j) big(free[j], j) = -scale_[free[j]];
      big.block(nv, 0, r, n) = A.leftCols(n);
      big.block(nv, z, r, r) = A.rightCols(r);
      Vec weight(N), upper(n + nv + M), lower(n + nv + M);
      weight.head(n) = H.head(n);
      weight.segment(n, nv).setConstant(RAMP_END_WEIGHT);
      weight.segment(z, r) = H.tail(r);
      weight.tail(r2).setConstant(POSITION_WEIGHT);
      upper.head(n) = bu.head(n);
      lower.head(n) = bl.head(n);
      for (int i = 0; i < nv; ++i) {
        upper[n + i] = (box_hi_[i] - tau0[i]) / scale_[i];
        lower[n + i] = (box_lo_[i] - tau0[i]) / scale_[i];
        const double ramp = std::min(c_.torque_rate[i] * (T - dt), NO_BOUND);
        upper[z + i] = ramp;
        lower[z + i] = -ramp;
      }
      upper.segment(z + nv, r) = bu.tail(r);
      lower.segment(z + nv, r) = bl.tail(r);
      for (int q = 0; q < r2; ++q) {
        const int w = keep[q];
        big.block(nv + r + q, 0, 1, z) = rows[w] / unit[w];
        big(nv + r + q, z + r + q) = -1.0;
        upper[z + nv + r + q] = bound[w] / unit[w];
        lower[z + nv + r + q] = -NO_BOUND;
      }
      ok = solve_qp(weight, big, upper, lower, z, y);
    }
    if (!ok) {
      if (!have && r2 > 0) have = solve_qp(H, A, bu, bl, n, x);
      break;
    }
    x = y;
    have = true;
    Vec dtau = Vec::Zero(nv);
    for (int j = 0; j < n; ++j) dtau[free[j]] = scale_[free[j]] * y[j];
    Vec end = dtau;
    if (r2 > 0) {
      for (int i = 0; i < nv; ++i) end[i] = scale_[i] * y[n + i];
      for (int w : keep) watched[row_dof[w]] = 1;
    }
    reach(a0 + minv_ * dtau, a0 + minv_ * end, reached);
    bool more = false;
    for (int i = 0; i < nv; ++i) more = more || (reached[i] && !watched[i]);
    if (!more) break;
    for (int i = 0; i < nv; ++i) watched[i] = watched[i] || reached[i];
  }
  return have;
}

}  // namespace jointshield
