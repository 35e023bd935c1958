#include "servo.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unsupported/Eigen/MatrixFunctions>
#include <utility>

namespace hoap2 {

Servo::Servo(const ServoParams& p, Eigen::VectorXd lower, Eigen::VectorXd upper, Eigen::VectorXd vmax)
    : p_(p), lower_(std::move(lower)), upper_(std::move(upper)), vmax_(std::move(vmax)) {
  if (p_.order != 1 && p_.order != 2) throw std::invalid_argument("servo order must be 1 or 2");
  if (!(p_.tau > 0.0) || !(p_.dt > 0.0) || !(p_.zeta > 0.0) || !std::isfinite(p_.ff_gain))
    throw std::invalid_argument("servo: tau, dt and zeta must be positive");
  if (p_.extrapolate_steps < 0) throw std::invalid_argument("servo: extrapolation must be >= 0 steps");
  decay_ = std::exp(-p_.dt / p_.tau);
  // e = q − r, ė = q̇ − v_r:  d/dt [e; ė] = A [e; ė] + B u,  u = 2ζω(k_ff − 1)·v_r
  const double w = 1.0 / p_.tau;
  Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
  m(0, 1) = 1.0;
  m(1, 0) = -w * w;
  m(1, 1) = -2.0 * p_.zeta * w;
  m(1, 2) = 1.0;
  const Eigen::Matrix3d e = (m * p_.dt).exp();
  phi_ = e.topLeftCorner<2, 2>();
  gamma_ = e.topRightCorner<2, 1>();
  reset(Eigen::VectorXd::Zero(lower_.size()).cwiseMax(lower_).cwiseMin(upper_));
}

void Servo::reset(const Eigen::VectorXd& q) {
  if (q.size() != lower_.size()) throw std::invalid_argument("servo: posture has the wrong size");
  q_ = q.cwiseMax(lower_).cwiseMin(upper_);
  qd_ = Eigen::VectorXd::Zero(q_.size());
  hold_here();
}

void Servo::set_reference(const Eigen::VectorXd& p, const Eigen::VectorXd& v, int due_steps) {
  ref_p_ = p;
  ref_v_ = v;
  ref_left_ = std::max(due_steps, -p_.extrapolate_steps);
}

Eigen::VectorXd Servo::reference() const {
  const int t = std::max(ref_left_, -p_.extrapolate_steps);
  return ref_p_ - ref_v_ * (t * p_.dt);
}

void Servo::hold_here() {
  ref_p_ = q_;
  ref_v_ = Eigen::VectorXd::Zero(q_.size());
  ref_left_ = 0;
}

void Servo::step(const std::vector<bool>& held) {
  const double dt = p_.dt;
  const bool moving = ref_left_ > -p_.extrapolate_steps;  // on the line; else held at its last point
  const double t_left = std::max(ref_left_, -p_.extrapolate_steps) * dt;  // from this step's start to the due time
  for (Eigen::Index i = 0; i < q_.size(); ++i) {
    if (static_cast<std::size_t>(i) < held.size() && held[static_cast<std::size_t>(i)]) {
      qd_[i] = 0.0;
      continue;
    }
    const double vr = moving ? ref_v_[i] : 0.0;
    const double r0 = ref_p_[i] - ref_v_[i] * t_left;  // reference at the start of the step
    const double r1 = r0 + vr * dt;             // ... and at its end
    double q1 = 0.0;
    double qd1 = 0.0;
    if (p_.order == 1) {
      const double e1 = (q_[i] - r0) * decay_ + (p_.ff_gain - 1.0) * vr * p_.tau * (1.0 - decay_);
      q1 = r1 + e1;
    } else {
      const double u = 2.0 * p_.zeta / p_.tau * (p_.ff_gain - 1.0) * vr;
      const Eigen::Vector2d x0(q_[i] - r0, qd_[i] - vr);
      const Eigen::Vector2d x1 = phi_ * x0 + gamma_ * u;
      q1 = r1 + x1[0];
      qd1 = vr + x1[1];
    }
    const double dmax = vmax_[i] * dt;
    double dq = std::clamp(q1 - q_[i], -dmax, dmax);
    double qn = q_[i] + dq;
    if (qn < lower_[i] || qn > upper_[i]) {
      qn = std::clamp(qn, lower_[i], upper_[i]);
      dq = qn - q_[i];
      qd1 = 0.0;
    }
    if (p_.order == 1) {
      qd_[i] = dq / dt;
    } else {
      qd_[i] = std::clamp(qd1, -vmax_[i], vmax_[i]);
    }
    q_[i] = qn;
  }
  if (moving) --ref_left_;
}

void Servo::displace(const Eigen::VectorXd& dq) {
  if (dq.size() != q_.size()) throw std::invalid_argument("servo: offset has the wrong size");
  q_ = (q_ + dq).cwiseMax(lower_).cwiseMin(upper_);
}

}  // namespace hoap2
