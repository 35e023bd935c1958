#include "options.hpp"

#include <cmath>
#include <cstdlib>
#include <functional>
#include <map>
#include <sstream>
#include <stdexcept>

#include "bucket_scene.hpp"

#ifndef HOAP2_DEFAULT_ROBOT_FILE
#define HOAP2_DEFAULT_ROBOT_FILE "host_tools/dsmod/core/robots/hoap2.json"
#endif

namespace hoap2 {
namespace {

double to_double(const std::string& opt, const std::string& s) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0' || !std::isfinite(v)) throw std::invalid_argument(opt + ": not a number: '" + s + "'");
  return v;
}

double positive(const std::string& opt, const std::string& s) {
  const double v = to_double(opt, s);
  if (!(v > 0.0)) throw std::invalid_argument(opt + ": must be positive");
  return v;
}

double non_negative(const std::string& opt, const std::string& s) {
  const double v = to_double(opt, s);
  if (!(v >= 0.0)) throw std::invalid_argument(opt + ": must be >= 0");
  return v;
}

std::vector<double> to_list(const std::string& opt, const std::string& s) {
  std::vector<double> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(to_double(opt, item));
  if (out.empty()) throw std::invalid_argument(opt + ": empty list");
  return out;
}

}  // namespace

std::string usage() {
  return R"(usage: hoap2_sim [options]
Simulated joint server speaking LCM: the Hoap2 by default, or any robot description the host tools take
(dsmod robot import); see host_tools/hoap2_sim/README.md.
  --robot-file PATH       robot description file (default: the repository's host_tools/dsmod/core/robots/hoap2.json;
                          e.g. data/robots/panda.json)
  --robot NAME            the robot of that file: hoap2 | hoap2_bimanual in the default one (default: hoap2 if the
                          file has it, else the file's only robot)
  --fk                    no LCM: read postures from stdin (one per line, numbers separated by spaces or
                          commas), print the end-effector positions (%.17g), one line each
  --bench N               no LCM: step the plant N internal steps holding the start posture, print the rate
  --gravity               mujoco, no LCM: read postures from stdin like --fk, print the servo's gravity
                          feed-forward G(q) there [N m] (%.17g), one line each
  --lockstep | --realtime clock mode (default lockstep: one tick per received command)
  --rate HZ               controller rate (default 100; must divide the internal rate)
  --internal-rate HZ      servo integration rate (default 1000)
  --guard-ms MS           lockstep start guard: republish the state every MS until a command (default 50)
  --lcm-url URL           LCM provider (default: LCM_DEFAULT_URL or LCM's default)
  --channel-state/-command/-teach/-control/-perturbation/-task/-obstacles/-gripper NAME   channel names
  --obstacles-publish     publish the scene's objects (dsm.obstacles_t: bucket body and bar, or tray and
                          bars, then the extra objects) before every joint state, same utime (default: only
                          when the scene has extra objects, --obstacle or the MuJoCo model's)
  --no-obstacles-publish  never publish them
  --obstacles-channel NAME  their channel (default DSM_OBSTACLES; the same as --channel-obstacles)
  --obstacle SPEC         an extra object in the scene (repeatable): sphere:X,Y,Z,R | box:X,Y,Z,HX,HY,HZ[,YAW] |
                          cylinder:X,Y,Z,R,H (vertical, base at Z) | capsule:X1,Y1,Z1,X2,Y2,Z2,R (chest frame,
                          metres), each optionally :grasp (a grasp target: the hand may touch it); a contact
                          for every limb sphere, published with id 100 + k (k from 0); mujoco: must be the
                          model's (python -m dsmod.loop.mjcf PATH --obstacle SPEC ...)
  --start-posture a,b,..  start posture in rad (default: the robot's rest posture)
  --max-ticks N           exit after N controller ticks (default: run until CMD_QUIT or a signal)
  --utime-base US         lockstep: utime of tick 0 in microseconds (default: wall clock at start)
  --servo-order 1|2       first- or second-order servo (default 1)
  --tau S                 servo time constant (default 0.015; order 2: natural frequency 1/tau)
  --zeta Z                order-2 damping ratio (default 1)
  --ff-gain K             velocity feed-forward weight (default 1)
  --handle x,y,z          handle position in the robot's base frame (the Hoap2's chest; default 0.10,0.12,-0.03;
                          dsmod sim places it for other robots and sends it with CMD_RESET)
  --bucket-yaw RAD        direction of the handle bar about z (default pi/2: bar along y)
  --scene bucket|tray     the task scene (default bucket); tray (two hands, e.g. --robot hoap2_bimanual): a
                          tray with two handle bars, --handle its centre (default 0.11,0,-0.03), --bucket-yaw
                          the direction right -> left handle (tray_scene.hpp)
  --tray-half-width M     tray: centre to each handle (default 0.10)
  --bucket-radius M  --rim-drop M  --bucket-height M  --handle-length M  --handle-radius M
  --hand-radius M  --hand-length M  --forearm-radius M  --grasp-radius M  --approach-length M  --approach-descent M
  --min-bar-angle DEG  --max-elevation DEG   grasp orientation tolerances (default 60, 20)
  --physics kinematic|mujoco   the plant (default kinematic: the servo model, geometric contact, bit-exact)
  --mjcf PATH             mujoco: the model (python -m dsmod.loop.mjcf PATH writes it); the bucket geometry
                          comes from it, the --bucket-*/--rim-drop/--handle-*/--hand-*/--forearm-* options do not
  --joint-noise STD       mujoco: Gaussian noise on the published joint positions [rad] (default 0)
  --command-latency N     mujoco: commands take effect N controller ticks after arrival (default 0)
  --seed N                mujoco: seed of the joint noise (default 1)
  --grasp-max-displacement M   mujoco: a grasp needs the bucket moved less than M since the reset (default 0.005)
  --grasp-max-tilt DEG    mujoco: ... and tilted less than DEG (default 5)
  --settle-s S            mujoco: the bucket settles on the table for S at each reset (default 0.3)
  --servo-gravity on|off  mujoco: the servo's gravity feed-forward, the model's gravity torque at the joints'
                          posture (default on; off with --servo-ki 0: the PD servo, which sags under gravity)
  --servo-gravity-scale S mujoco: the feed-forward is S times the model's gravity (default 1; S != 1 stands for
                          a mass model error, which the integral action takes up)
  --servo-ki KI           mujoco: the servo's integral gain [N m/(rad s)] (default 2000; 0: no integral action)
  --servo-i-max NM        mujoco: bound of the integral torque [N m] (default 1)
  --servo-i-zone RAD      mujoco: the integral runs only while the servo error is within RAD (default 0.005)
  -h, --help
)";
}

Options parse_options(int argc, char** argv) {
  Options o;
  o.robot_file = HOAP2_DEFAULT_ROBOT_FILE;
  TrayParams tray;
  bool use_tray = false;
  using Setter = std::function<void(const std::string&, const std::string&)>;
  const std::map<std::string, Setter> with_value = {
      {"--robot-file", [&](auto&, auto& v) { o.robot_file = v; }},
      {"--robot", [&](auto&, auto& v) { o.robot = v; }},
      {"--rate", [&](auto& k, auto& v) { o.rate = positive(k, v); }},
      {"--internal-rate", [&](auto& k, auto& v) { o.internal_rate = positive(k, v); }},
      {"--guard-ms", [&](auto& k, auto& v) { o.guard_s = positive(k, v) / 1000.0; }},
      {"--lcm-url", [&](auto&, auto& v) { o.lcm_url = v; }},
      {"--channel-state", [&](auto&, auto& v) { o.channels.state = v; }},
      {"--channel-command", [&](auto&, auto& v) { o.channels.command = v; }},
      {"--channel-teach", [&](auto&, auto& v) { o.channels.teach = v; }},
      {"--channel-control", [&](auto&, auto& v) { o.channels.control = v; }},
      {"--channel-perturbation", [&](auto&, auto& v) { o.channels.perturbation = v; }},
      {"--channel-task", [&](auto&, auto& v) { o.channels.task = v; }},
      {"--channel-obstacles", [&](auto&, auto& v) { o.channels.obstacles = v; }},
      {"--channel-gripper", [&](auto&, auto& v) { o.channels.gripper = v; }},
      {"--obstacles-channel", [&](auto&, auto& v) { o.channels.obstacles = v; }},
      {"--obstacle", [&](auto&, auto& v) { o.obstacles.push_back(parse_obstacle(v)); }},
      {"--start-posture", [&](auto& k, auto& v) { o.start = to_list(k, v); }},
      {"--max-ticks",
       [&](auto& k, auto& v) {
         const double d = to_double(k, v);
         if (d < 0 || d != std::floor(d)) throw std::invalid_argument(k + ": must be a non-negative integer");
         o.max_ticks = static_cast<std::int64_t>(d);
       }},
      {"--bench",
       [&](auto& k, auto& v) {
         const double d = to_double(k, v);
         if (d < 1 || d != std::floor(d)) throw std::invalid_argument(k + ": must be a positive integer");
         o.bench_steps = static_cast<std::int64_t>(d);
       }},
      {"--utime-base", [&](auto& k, auto& v) { o.utime_base = static_cast<std::int64_t>(to_double(k, v)); }},
      {"--servo-order",
       [&](auto& k, auto& v) {
         if (v != "1" && v != "2") throw std::invalid_argument(k + ": must be 1 or 2");
         o.servo.order = v == "1" ? 1 : 2;
       }},
      {"--tau", [&](auto& k, auto& v) { o.servo.tau = positive(k, v); }},
      {"--zeta", [&](auto& k, auto& v) { o.servo.zeta = positive(k, v); }},
      {"--ff-gain", [&](auto& k, auto& v) { o.servo.ff_gain = to_double(k, v); }},
      {"--handle",
       [&](auto& k, auto& v) {
         const auto l = to_list(k, v);
         if (l.size() != 3) throw std::invalid_argument(k + ": needs x,y,z");
         o.scene.handle = {l[0], l[1], l[2]};
         o.handle_set = true;
       }},
      {"--scene",
       [&](auto& k, auto& v) {
         if (v != "bucket" && v != "tray") throw std::invalid_argument(k + ": must be bucket or tray");
         use_tray = v == "tray";
       }},
      {"--tray-half-width", [&](auto& k, auto& v) { tray.half_width = positive(k, v); }},
      {"--bucket-yaw", [&](auto& k, auto& v) { o.scene.yaw = to_double(k, v); }},
      {"--bucket-radius", [&](auto& k, auto& v) { o.scene.bucket_radius = positive(k, v); }},
      {"--rim-drop", [&](auto& k, auto& v) { o.scene.rim_drop = to_double(k, v); }},
      {"--bucket-height", [&](auto& k, auto& v) { o.scene.bucket_height = positive(k, v); }},
      {"--handle-length", [&](auto& k, auto& v) { o.scene.handle_length = positive(k, v); }},
      {"--handle-radius", [&](auto& k, auto& v) { o.scene.handle_radius = positive(k, v); }},
      {"--hand-radius", [&](auto& k, auto& v) { o.scene.hand_radius = positive(k, v); }},
      {"--hand-length", [&](auto& k, auto& v) { o.scene.hand_length = to_double(k, v); }},
      {"--forearm-radius", [&](auto& k, auto& v) { o.scene.forearm_radius = positive(k, v); }},
      {"--grasp-radius", [&](auto& k, auto& v) { o.scene.grasp_radius = positive(k, v); }},
      {"--approach-length", [&](auto& k, auto& v) { o.scene.approach_length = positive(k, v); }},
      {"--approach-descent", [&](auto& k, auto& v) { o.scene.approach_descent = to_double(k, v); }},
      {"--min-bar-angle", [&](auto& k, auto& v) { o.scene.min_bar_angle_deg = to_double(k, v); }},
      {"--max-elevation", [&](auto& k, auto& v) { o.scene.max_elevation_deg = to_double(k, v); }},
      {"--physics",
       [&](auto& k, auto& v) {
         if (v != "kinematic" && v != "mujoco") throw std::invalid_argument(k + ": must be kinematic or mujoco");
         o.physics = v == "mujoco";
       }},
      {"--mjcf", [&](auto&, auto& v) { o.phys.mjcf = v; }},
      {"--joint-noise",
       [&](auto& k, auto& v) {
         o.phys.joint_noise = to_double(k, v);
         if (o.phys.joint_noise < 0.0) throw std::invalid_argument(k + ": must be >= 0");
       }},
      {"--command-latency",
       [&](auto& k, auto& v) {
         const double d = to_double(k, v);
         if (d < 0 || d > 100 || d != std::floor(d)) throw std::invalid_argument(k + ": must be an integer 0..100");
         o.phys.latency_ticks = static_cast<int>(d);
       }},
      {"--seed",
       [&](auto& k, auto& v) {
         const double d = to_double(k, v);
         if (d < 0 || d != std::floor(d)) throw std::invalid_argument(k + ": must be a non-negative integer");
         o.phys.seed = static_cast<std::uint64_t>(d);
       }},
      {"--grasp-max-displacement", [&](auto& k, auto& v) { o.phys.grasp_max_displacement = positive(k, v); }},
      {"--grasp-max-tilt", [&](auto& k, auto& v) { o.phys.grasp_max_tilt_deg = positive(k, v); }},
      {"--settle-s", [&](auto& k, auto& v) { o.phys.settle_s = to_double(k, v); }},
      {"--servo-gravity",
       [&](auto& k, auto& v) {
         if (v != "on" && v != "off") throw std::invalid_argument(k + ": must be on or off");
         o.phys.servo.gravity = v == "on";
       }},
      {"--servo-gravity-scale", [&](auto& k, auto& v) { o.phys.servo.gravity_scale = to_double(k, v); }},
      {"--servo-ki", [&](auto& k, auto& v) { o.phys.servo.ki = non_negative(k, v); }},
      {"--servo-i-max", [&](auto& k, auto& v) { o.phys.servo.i_max = non_negative(k, v); }},
      {"--servo-i-zone", [&](auto& k, auto& v) { o.phys.servo.i_zone = non_negative(k, v); }},
  };
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    std::string value;
    bool has_value = false;
    if (const auto eq = arg.find('='); arg.rfind("--", 0) == 0 && eq != std::string::npos) {
      value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
      has_value = true;
    }
    if (arg == "-h" || arg == "--help") {
      o.help = true;
    } else if (arg == "--fk") {
      o.fk_mode = true;
    } else if (arg == "--gravity") {
      o.gravity_mode = true;
    } else if (arg == "--lockstep") {
      o.realtime = false;
    } else if (arg == "--realtime") {
      o.realtime = true;
    } else if (arg == "--obstacles-publish") {
      o.obstacles_publish = Options::Publish::On;
    } else if (arg == "--no-obstacles-publish") {
      o.obstacles_publish = Options::Publish::Off;
    } else if (const auto it = with_value.find(arg); it != with_value.end()) {
      if (!has_value) {
        if (i + 1 >= argc) throw std::invalid_argument(arg + ": missing value");
        value = argv[++i];
      }
      it->second(arg, value);
    } else {
      throw std::invalid_argument("unknown option '" + arg + "' (see --help)");
    }
  }
  const double steps = o.internal_rate / o.rate;
  if (std::abs(steps - std::round(steps)) > 1e-9 || std::round(steps) < 1)
    throw std::invalid_argument("--rate must divide --internal-rate (" + std::to_string(o.internal_rate) + " Hz)");
  o.servo.dt = 1.0 / o.internal_rate;
  if (o.physics && o.phys.mjcf.empty()) throw std::invalid_argument("--physics mujoco needs --mjcf PATH");
  if (!o.physics && !o.phys.mjcf.empty()) throw std::invalid_argument("--mjcf needs --physics mujoco");
  if (o.gravity_mode && !o.physics) throw std::invalid_argument("--gravity needs --physics mujoco");
  if (o.gravity_mode && o.fk_mode) throw std::invalid_argument("--gravity and --fk: one at a time");
  if (use_tray) {
    if (o.physics) throw std::invalid_argument("--scene tray: the kinematic plant only (not --physics mujoco)");
    if (o.handle_set) tray.center = o.scene.handle;
    o.tray = tray;
  }
  const int own = use_tray ? TrayScene::kObjects : BucketScene::kObjects;
  if (own + static_cast<int>(o.obstacles.size()) > kMaxObstacles)
    throw std::invalid_argument("--obstacle: " + std::to_string(o.obstacles.size()) + " extra objects, the " +
                                (use_tray ? "tray" : "bucket") + " scene has " + std::to_string(own) +
                                " of its own and the controller takes at most " + std::to_string(kMaxObstacles) +
                                " (at most " + std::to_string(kMaxObstacles - own) + " --obstacle)");
  return o;
}

}  // namespace hoap2
