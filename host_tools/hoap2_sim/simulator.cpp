#include "simulator.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "bucket_scene.hpp"

namespace hoap2 {

void Simulator::gripper(bool close) { scene_->set_gripper(close); }

std::unique_ptr<Scene> make_scene(const SimConfig& cfg) {
  if (cfg.tray) return std::make_unique<TrayScene>(cfg.scene, *cfg.tray);
  return std::make_unique<BucketScene>(cfg.scene);
}

Simulator::Simulator(Kinematics kin, SimConfig cfg)
    : kin_(std::move(kin)),
      cfg_(std::move(cfg)),
      servo_(cfg_.servo, kin_.lower(), kin_.upper(), kin_.vmax()),
      scene_(make_scene(cfg_)),
      hold_until_(static_cast<std::size_t>(kin_.joints()), 0) {
  if (cfg_.steps_per_tick < 1) throw std::invalid_argument("steps per tick must be at least 1");
  scene_->set_extras(cfg_.extras);
  if (cfg_.start.size() == 0) cfg_.start = kin_.rest();
  if (!valid(cfg_.start)) throw std::invalid_argument("start posture: wrong number of angles or not finite");
  if (kin_.effectors() < 1) throw std::invalid_argument("robot '" + kin_.name() + "' has no end-effector");
  if (scene_->hands() > 1 && kin_.effectors() != scene_->hands())
    throw std::invalid_argument(std::string("the ") + scene_->name() + " scene needs a robot with " +
                                (scene_->hands() == 2 ? std::string("two") : std::to_string(scene_->hands())) + " hands, '" + kin_.name() + "' has " +
                                std::to_string(kin_.effectors()));
  reset_default();
}

bool Simulator::valid(const Eigen::VectorXd& v) const { return v.size() == joints() && v.allFinite(); }

void Simulator::reset_default() { reset(scene_->initial_pose(), scene_->initial_yaw(), cfg_.start); }

void Simulator::reset(const Eigen::Vector3d& handle, double yaw, const Eigen::VectorXd& posture) {
  if (!valid(posture) || !handle.allFinite() || !std::isfinite(yaw))
    throw std::invalid_argument("reset: bad handle pose or posture");
  servo_.reset(posture);
  scene_->reset(handle, yaw);
  pushes_.clear();
  std::fill(hold_until_.begin(), hold_until_.end(), 0);
  ticks_ = 0;
  observe_scene();
}

void Simulator::set_extras(const std::vector<Obstacle>& extras) {
  const std::size_t own = scene_->own_obstacles().size();
  if (own + extras.size() > static_cast<std::size_t>(kMaxObstacles))
    throw std::invalid_argument(std::to_string(extras.size()) + " extra objects: the " + scene_->name() + " scene has " +
                                std::to_string(own) + " of its own and the controller takes at most " +
                                std::to_string(kMaxObstacles));
  scene_->set_extras(extras);  // validates every object before it changes anything
}

void Simulator::set_mode(Mode m) {
  if (m != mode_) servo_.hold_here();
  mode_ = m;
}

void Simulator::command(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) {
  if (mode_ == Mode::Servo) servo_.set_reference(p, v, due_in(due_step));
}

void Simulator::teach(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) {
  if (mode_ == Mode::Passive) servo_.set_reference(p, v, due_in(due_step));
}

int Simulator::due_in(std::optional<std::int64_t> due_step) const {
  if (!due_step) return cfg_.steps_per_tick;  // unknown: one tick after its arrival
  const std::int64_t d = std::clamp<std::int64_t>(*due_step - steps_, -10 * cfg_.steps_per_tick, 10 * cfg_.steps_per_tick);
  return static_cast<int>(d);
}

void Simulator::push(const Eigen::VectorXd& offset, double duration_s) {
  const int n = static_cast<int>(std::lround(duration_s / cfg_.servo.dt));
  if (n <= 0) {
    servo_.displace(offset);
    observe_scene();
  } else {
    pushes_.push_back({offset / n, n});
  }
}

void Simulator::hold(const std::vector<bool>& mask, double duration_s) {
  const std::int64_t n = duration_s > 0.0 ? std::llround(duration_s / cfg_.servo.dt) : 0;
  for (std::size_t i = 0; i < hold_until_.size() && i < mask.size(); ++i)
    if (mask[i]) hold_until_[i] = steps_ + n;
}

void Simulator::step() {
  std::vector<bool> held(hold_until_.size());
  for (std::size_t i = 0; i < held.size(); ++i) held[i] = steps_ < hold_until_[i];
  servo_.step(held);
  for (Push& p : pushes_) {
    Eigen::VectorXd dq = p.per_step;
    for (std::size_t i = 0; i < held.size(); ++i)
      if (held[i]) dq[static_cast<Eigen::Index>(i)] = 0.0;
    servo_.displace(dq);
    --p.steps_left;
  }
  pushes_.erase(std::remove_if(pushes_.begin(), pushes_.end(), [](const Push& p) { return p.steps_left <= 0; }),
                pushes_.end());
  ++steps_;
  observe_scene();
}

void Simulator::end_tick() {
  scene_->end_tick();
  ++ticks_;
}

void Simulator::observe_scene() {
  const Frames f = kin_.frames(servo_.position());
  std::vector<LimbPose> limbs;
  limbs.reserve(static_cast<std::size_t>(kin_.effectors()));
  for (int e = 0; e < kin_.effectors(); ++e)
    limbs.push_back(kin_.limb(f, e));
  scene_->observe(limbs);
}

}  // namespace hoap2
