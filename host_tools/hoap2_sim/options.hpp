// Command-line options of hoap2_sim (see --help and README.md).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "obstacle.hpp"
#include "plant.hpp"
#include "scene.hpp"
#include "servo.hpp"
#include "tray_scene.hpp"

namespace hoap2 {

struct Channels {
  std::string state = "DSM_JOINT_STATE";
  std::string command = "DSM_JOINT_COMMAND";
  std::string teach = "DSM_TEACH";
  std::string control = "DSM_SIM_CONTROL";
  std::string perturbation = "DSM_PERTURBATION";
  std::string task = "DSM_TASK_STATUS";
  std::string obstacles = "DSM_OBSTACLES";
  std::string gripper = "DSM_GRIPPER";  // dsm.gripper_t: close (hold the bucket at a grasp) / open
};

struct Options {
  std::string robot_file;
  std::string robot;  // empty: "hoap2" if the file has it, else the file's only robot
  bool fk_mode = false;
  bool gravity_mode = false;     // --gravity (mujoco): postures on stdin, the servo's gravity feed-forward out
  std::int64_t bench_steps = 0;  // --bench N: step the plant N internal steps, no LCM, print the rate
  bool realtime = false;      // default lockstep
  double rate = 100.0;        // Hz, controller rate
  double internal_rate = 1000.0;
  double guard_s = 0.05;      // lockstep start guard: republish period
  std::string lcm_url;        // empty: LCM default (LCM_DEFAULT_URL)
  Channels channels;
  std::vector<double> start;  // empty: the robot's rest posture
  std::int64_t max_ticks = 0; // 0: no limit
  std::optional<std::int64_t> utime_base;
  ServoParams servo;
  SceneParams scene;
  bool handle_set = false;          // --handle given (the tray scene: the tray's centre)
  std::optional<TrayParams> tray;   // --scene tray (default: the bucket)
  std::vector<Obstacle> obstacles;  // --obstacle SPEC (repeatable): extra objects of the scene
  // the scene's objects on channels.obstacles before every joint state: --obstacles-publish (on),
  // --no-obstacles-publish (off), neither (auto): when the scene has extra objects (--obstacle, or the MuJoCo
  // model's), so that a run without them is the loop it was before the list existed; main() resolves auto
  enum class Publish { Auto, On, Off } obstacles_publish = Publish::Auto;
  bool publish_obstacles = false;  // resolved
  bool physics = false;  // --physics mujoco (default kinematic)
  PhysicsParams phys;
  bool help = false;
};

// Parses argv; throws std::invalid_argument("one-line problem") on a bad option.
Options parse_options(int argc, char** argv);
std::string usage();

}  // namespace hoap2
