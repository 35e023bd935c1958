// The simulated Hoap2 without any I/O: kinematics + servo + perturbations + bucket scene, advanced one
// internal step (1 kHz) or one controller tick at a time. Deterministic.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <vector>

#include "bucket_scene.hpp"
#include "kinematics.hpp"
#include "servo.hpp"

namespace hoap2 {

enum class Mode : std::int8_t { Servo = 0, Passive = 1 };

struct SimConfig {
  ServoParams servo;
  SceneParams scene;
  int steps_per_tick = 10;     // internal steps per controller tick
  Eigen::VectorXd start;       // start posture (size n)
};

class Simulator {
 public:
  Simulator(Kinematics kin, SimConfig cfg);

  const Kinematics& kinematics() const { return kin_; }
  int joints() const { return kin_.joints(); }
  int steps_per_tick() const { return cfg_.steps_per_tick; }
  double tick_seconds() const { return cfg_.steps_per_tick * cfg_.servo.dt; }

  // Scene reset: handle pose and start posture (joints at rest there, servo mode unchanged, holds and
  // pushes cancelled, task status cleared). The tick counter restarts; the clock (steps()) goes on.
  void reset(const Eigen::Vector3d& handle, double yaw, const Eigen::VectorXd& posture);
  void reset_default();
  // Servo ↔ passive. A change makes the joints hold where they are until the next command/teach.
  void set_mode(Mode m);
  Mode mode() const { return mode_; }

  // Joint command (controller) and teacher command: each applies only in its own mode. p is due at the
  // internal step `due_step` (the end of the tick after the state the command answers; unknown: one tick
  // after now), moving at v (rad/s); see servo.hpp.
  void command(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step = {});
  void teach(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step = {});
  // Perturbations: an offset added to the joints at once (duration ≤ 0) or spread evenly over the
  // duration; a hold that freezes the masked joints for the duration (duration ≤ 0 releases them).
  void push(const Eigen::VectorXd& offset, double duration_s);
  void hold(const std::vector<bool>& mask, double duration_s);

  void step();  // one internal step
  void tick();      // one controller tick: steps_per_tick steps, then end_tick()
  void end_tick();  // closes a controller tick (contact accounting, tick counter)

  const Eigen::VectorXd& position() const { return servo_.position(); }
  const Eigen::VectorXd& velocity() const { return servo_.velocity(); }
  std::int64_t steps() const { return steps_; }        // internal steps since start (the clock)
  std::int64_t ticks() const { return ticks_; }        // controller ticks since the last reset
  const TaskState& task() const { return scene_.state(); }
  const BucketScene& scene() const { return scene_; }

 private:
  struct Push {
    Eigen::VectorXd per_step;
    int steps_left;
  };
  void observe_scene();
  bool valid(const Eigen::VectorXd& v) const;
  int due_in(std::optional<std::int64_t> due_step) const;

  Kinematics kin_;
  SimConfig cfg_;
  Servo servo_;
  BucketScene scene_;
  Mode mode_ = Mode::Servo;
  std::vector<Push> pushes_;
  std::vector<std::int64_t> hold_until_;  // per joint, internal step index (exclusive)
  std::int64_t steps_ = 0;
  std::int64_t ticks_ = 0;
};

}  // namespace hoap2
