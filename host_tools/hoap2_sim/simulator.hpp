// The kinematic backend of the joint server (plant.hpp): kinematics + servo + perturbations + the task scene
// (scene.hpp: the bucket or the tray), advanced one internal step (1 kHz) or one controller tick at a time,
// without any I/O. Deterministic.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "kinematics.hpp"
#include "plant.hpp"
#include "scene.hpp"
#include "servo.hpp"
#include "tray_scene.hpp"

namespace hoap2 {

struct SimConfig {
  ServoParams servo;
  SceneParams scene;
  std::optional<TrayParams> tray;  // set: the tray scene (tray_scene.hpp) instead of the bucket
  int steps_per_tick = 10;     // internal steps per controller tick
  Eigen::VectorXd start;       // start posture (size n)
  std::vector<Obstacle> extras;  // extra objects of the scene (--obstacle): contact geometry, published
};

// The scene of a configuration: the tray scene if cfg.tray is set, else the bucket scene, at its default pose.
std::unique_ptr<Scene> make_scene(const SimConfig& cfg);

class Simulator final : public Plant {
 public:
  Simulator(Kinematics kin, SimConfig cfg);

  const Kinematics& kinematics() const override { return kin_; }
  int steps_per_tick() const override { return cfg_.steps_per_tick; }
  double tick_seconds() const { return cfg_.steps_per_tick * cfg_.servo.dt; }

  // Scene reset: handle pose and start posture (joints at rest there, servo mode unchanged, holds and
  // pushes cancelled, task status cleared). The tick counter restarts; the clock (steps()) goes on.
  void reset(const Eigen::Vector3d& handle, double yaw, const Eigen::VectorXd& posture) override;
  void set_extras(const std::vector<Obstacle>& extras) override;
  void reset_default();
  // Servo ↔ passive. A change makes the joints hold where they are until the next command/teach.
  void set_mode(Mode m) override;
  Mode mode() const override { return mode_; }

  // Joint command (controller) and teacher command: each applies only in its own mode. p is due at the
  // internal step `due_step` (the end of the tick after the state the command answers; unknown: one tick
  // after now), moving at v (rad/s); see servo.hpp.
  void command(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step = {}) override;
  void teach(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step = {}) override;
  // Perturbations: an offset added to the joints at once (duration ≤ 0) or spread evenly over the
  // duration; a hold that freezes the masked joints for the duration (duration ≤ 0 releases them).
  void push(const Eigen::VectorXd& offset, double duration_s) override;
  void hold(const std::vector<bool>& mask, double duration_s) override;
  void gripper(bool close) override;

  void step() override;      // one internal step
  void end_tick() override;  // closes a controller tick (contact accounting, tick counter)

  const Eigen::VectorXd& position() const override { return servo_.position(); }
  const Eigen::VectorXd& velocity() const override { return servo_.velocity(); }
  std::int64_t steps() const override { return steps_; }  // internal steps since start (the clock)
  std::int64_t ticks() const override { return ticks_; }  // controller ticks since the last reset
  const TaskState& task() const override { return scene_->state(); }
  const Scene& scene() const { return *scene_; }
  std::vector<Obstacle> obstacles() const override { return scene_->obstacles(); }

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
  std::unique_ptr<Scene> scene_;
  Mode mode_ = Mode::Servo;
  std::vector<Push> pushes_;
  std::vector<std::int64_t> hold_until_;  // per joint, internal step index (exclusive)
  std::int64_t steps_ = 0;
  std::int64_t ticks_ = 0;
};

}  // namespace hoap2
