// The plant the LCM front end drives: the joints, their servos, perturbations and the task scene (scene.hpp),
// advanced one internal step or one controller tick at a time, with no I/O. Two backends implement it:
// Simulator (kinematic: the servo model integrated exactly, a geometric contact test; deterministic to the
// bit) and MujocoPlant (physics: the MJCF of dsmod.loop.mjcf stepped by MuJoCo, position servos with
// torque limits, the bucket a free body).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "kinematics.hpp"
#include "obstacle.hpp"
#include "scene.hpp"

namespace hoap2 {

enum class Mode : std::int8_t { Servo = 0, Passive = 1 };

// The physics backend's position servo beyond its PD law (physics_mujoco.hpp, "Servo"; hoap2_sim --servo-*).
struct PhysicsServo {
  bool gravity = true;         // gravity feed-forward: the model's gravity torque at the joints' posture
  double gravity_scale = 1.0;  // the feed-forward's gravity is this times the model's (≠ 1: a mass model error)
  double ki = 2000.0;          // N·m/(rad·s), integral gain (0: no integral action)
  double i_max = 1.0;          // N·m, bound of the integral torque
  double i_zone = 0.005;       // rad: the integral runs only while |r − q| is within this
};

// Options of the physics backend (hoap2_sim --physics mujoco; see physics_mujoco.hpp).
struct PhysicsParams {
  PhysicsServo servo;                  // gravity feed-forward and integral action
  std::string mjcf;                    // the model (dsmod.loop.mjcf); required
  double joint_noise = 0.0;            // rad, std of the Gaussian noise on the sensed (published) positions
  int latency_ticks = 0;               // commands take effect this many controller ticks after arrival
  std::uint64_t seed = 1;              // of the noise
  double grasp_max_displacement = 0.005;  // m: a grasp needs the bucket within this of its reset pose
  double grasp_max_tilt_deg = 5.0;        // and tilted less than this
  double settle_s = 0.3;               // at reset the bucket settles on the table this long (robot pinned)
};

class Plant {
 public:
  Plant() = default;
  Plant(const Plant&) = delete;
  Plant& operator=(const Plant&) = delete;
  virtual ~Plant() = default;

  virtual const Kinematics& kinematics() const = 0;
  int joints() const { return kinematics().joints(); }
  virtual int steps_per_tick() const = 0;

  // Scene reset: handle pose and start posture (joints at rest there, mode unchanged, holds and pushes
  // cancelled, task status cleared). The tick counter restarts; the clock (steps()) goes on.
  virtual void reset(const Eigen::Vector3d& handle, double yaw, const Eigen::VectorXd& posture) = 0;
  // The extra objects of the scene (the --obstacle list, ids kExtraIdBase + k) from now on, for a persistent
  // loop's reset; std::invalid_argument (one line, nothing changed) for an invalid list, one that makes the
  // scene more than kMaxObstacles objects or (physics) one other than the model's bodies.
  virtual void set_extras(const std::vector<Obstacle>& extras) = 0;
  // Servo ↔ passive. A change makes the joints hold where they are until the next command/teach.
  virtual void set_mode(Mode m) = 0;
  virtual Mode mode() const = 0;
  // Joint command (controller) and teacher command, each only in its own mode: p due at the internal step
  // `due_step` (unknown: one tick after now), moving at v (rad/s); see servo.hpp.
  virtual void command(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) = 0;
  virtual void teach(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) = 0;
  // perturbation_t: KIND_OFFSET (offset over a duration, 0 = at once) and KIND_HOLD (masked joints held for
  // the duration; 0 releases them). What they do to the joints is the backend's (see its header).
  virtual void push(const Eigen::VectorXd& offset, double duration_s) = 0;
  virtual void hold(const std::vector<bool>& mask, double duration_s) = 0;
  // The hand (dsm.gripper_t): closed, it holds what it grasps (the bucket, from a tick with the grasp flag on)
  // until it opens; a plant without a hand ignores it.
  virtual void gripper(bool close) { (void)close; }

  virtual void step() = 0;      // one internal step
  virtual void end_tick() = 0;  // closes a controller tick (contact accounting, tick counter)
  void tick() {                 // one controller tick: steps_per_tick steps, then end_tick()
    for (int k = 0; k < steps_per_tick(); ++k) step();
    end_tick();
  }

  virtual const Eigen::VectorXd& position() const = 0;  // as sensed (published)
  virtual const Eigen::VectorXd& velocity() const = 0;
  virtual std::int64_t steps() const = 0;  // internal steps since start (the clock)
  virtual std::int64_t ticks() const = 0;  // controller ticks since the last reset
  virtual const TaskState& task() const = 0;
  // The objects of the scene now (obstacle.hpp; published as dsm.obstacles_t): the scene's own, then the
  // extra objects (--obstacle), ids stable across ticks and resets.
  virtual std::vector<Obstacle> obstacles() const = 0;
};

}  // namespace hoap2
