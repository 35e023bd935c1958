// Position-controlled joints: a servo stepped at the internal rate (1 kHz by default).
//
// A command (p, v) defines a reference segment over one controller tick of `horizon` internal steps:
//   r(s) = p − v·(horizon·dt − s) for 0 ≤ s < horizon·dt, then r = p (the command is reached at the end of
// the tick and held; the feed-forward ends with the segment, so a controller that stops talking leaves the
// joints standing at its last command). The joints track r with
//   order 1:  q̇ = k_ff·v_r + (r − q)/τ
//   order 2:  q̈ = ω²(r − q) + 2ζω(k_ff·v_r − q̇),  ω = 1/τ
// (v_r = ṙ), both integrated exactly over a step (zero-order hold), then limited: |Δq| ≤ vmax·dt per
// step (and |q̇| ≤ vmax), q clamped to [lower, upper] (a hard stop: the velocity there becomes zero).
// With k_ff = 1 a consistent command (q = p − v·h at its start) is tracked without lag; a step
// command (v = 0) is followed with the first- (second-) order lag.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace hoap2 {

struct ServoParams {
  int order = 1;          // 1 or 2
  double tau = 0.015;     // s, time constant (order 2: ω = 1/τ)
  double zeta = 1.0;      // order 2 damping ratio
  double ff_gain = 1.0;   // velocity feed-forward weight k_ff
  double dt = 0.001;      // s, internal step
};

class Servo {
 public:
  Servo(const ServoParams& p, Eigen::VectorXd lower, Eigen::VectorXd upper, Eigen::VectorXd vmax);

  // Joints at q (clamped to the limits), at rest, reference = q.
  void reset(const Eigen::VectorXd& q);
  // New reference segment (see above) that starts with the next step and lasts `horizon_steps` steps.
  void set_reference(const Eigen::VectorXd& p, const Eigen::VectorXd& v, int horizon_steps);
  // Reference = where the joints are now, no feed-forward.
  void hold_here();
  // One internal step; joints with held[i] stay where they are, at zero velocity.
  void step(const std::vector<bool>& held);
  // Displaces the joints (a push), clamped to the limits; velocities are unchanged.
  void displace(const Eigen::VectorXd& dq);

  const Eigen::VectorXd& position() const { return q_; }
  const Eigen::VectorXd& velocity() const { return qd_; }
  const ServoParams& params() const { return p_; }

 private:
  ServoParams p_;
  Eigen::VectorXd lower_, upper_, vmax_;
  Eigen::VectorXd q_, qd_;
  Eigen::VectorXd ref_p_, ref_v_;
  int ref_left_ = 0;        // steps left in the current reference segment
  double decay_ = 0.0;      // order 1: exp(−dt/τ)
  Eigen::Matrix2d phi_;     // order 2: exact transition of [e, ė]
  Eigen::Vector2d gamma_;   // order 2: response to a unit constant input
};

}  // namespace hoap2
