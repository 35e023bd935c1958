// Position-controlled joints: a servo stepped at the internal rate (1 kHz by default).
//
// A command (p, v) is a time-stamped sample of the reference trajectory: position p due at a given
// internal step (the end of the tick that follows the joint state the command answers), moving at v. The
// reference is the line through it,
//   r(t) = p + v·(t − t_due),
// from the command's arrival until the next command, and at most `extrapolate_steps` past t_due (then it
// holds where the line got to: a controller that stops talking leaves the joints standing within one tick
// of motion of its last command; a command with v = 0 is a plain set-point). A command whose due time is
// not known (no state_utime) is due `horizon` steps after its arrival. Since the line is anchored to the
// time of the state the command answers, not to the moment it arrives, the reference a real-time
// controller produces does not depend on the phase between its clock and the servo's; in lockstep (every
// command arrives exactly when its state was published) the segment of one tick runs from p − v·h to p.
// The joints track r with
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
  int extrapolate_steps = 10;  // the reference line goes on at most this far past its due time
};

class Servo {
 public:
  Servo(const ServoParams& p, Eigen::VectorXd lower, Eigen::VectorXd upper, Eigen::VectorXd vmax);

  // Joints at q (clamped to the limits), at rest, reference = q.
  void reset(const Eigen::VectorXd& q);
  // New reference line (see above) through p at `due_steps` internal steps from now (≤ 0: already due,
  // then the line is extrapolated, at most `extrapolate_steps` past its due time).
  void set_reference(const Eigen::VectorXd& p, const Eigen::VectorXd& v, int due_steps);
  // The reference at the start of the next step.
  Eigen::VectorXd reference() const;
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
  int ref_left_ = 0;        // steps from the next step's start to the reference's due time (< 0: past it)
  double decay_ = 0.0;      // order 1: exp(−dt/τ)
  Eigen::Matrix2d phi_;     // order 2: exact transition of [e, ė]
  Eigen::Vector2d gamma_;   // order 2: response to a unit constant input
};

}  // namespace hoap2
