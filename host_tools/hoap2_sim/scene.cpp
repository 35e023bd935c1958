#include "scene.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

namespace hoap2 {
namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
}

Eigen::Vector3d HandleBar::closest(const Eigen::Vector3d& c) const {
  const double s = std::clamp((c - h).dot(d), -0.5 * length, 0.5 * length);
  return h + s * d;
}

double HandleBar::touch(const Eigen::Vector3d& c, double r, bool hand_region, bool closing, double top_touch_deg,
                        std::int8_t& state) const {
  const Eigen::Vector3d k = closest(c);
  const double dist = (c - k).norm();
  const double pen = r + radius - dist;
  if (!(pen > 0.0)) {
    state = 0;
    return 0.0;
  }
  if (state == 0) {  // a new touch of the bar: classified once, for as long as it lasts
    bool grasping = false;
    if (hand_region) {
      const double nz = dist > 1e-12 ? (c - k).z() / dist : -1.0;  // engulfed at first touch: not from above
      grasping = nz >= std::cos(top_touch_deg * kDeg) || closing;
    }
    state = grasping ? 1 : 2;
  }
  return state == 2 ? pen : 0.0;
}

bool HandleBar::orientation_ok(const Eigen::Vector3d& forearm, const SceneParams& p) const {
  const Eigen::Vector3d u = forearm.normalized();
  const bool across = std::abs(u.dot(d)) <= std::cos(p.min_bar_angle_deg * kDeg);
  const bool not_up = u.z() <= std::sin(p.max_elevation_deg * kDeg);
  return across && not_up;
}

Obstacle HandleBar::obstacle(std::int32_t id) const {
  Obstacle ob;
  ob.id = id;
  ob.shape = Shape::Capsule;
  ob.flags = kFlagGraspTarget;
  ob.p = h - 0.5 * length * d;
  ob.q = h + 0.5 * length * d;
  ob.size = {radius, 0.0, 0.0};
  return ob;
}

void Approach::clear() {
  path_.clear();
  at_ = false;
  above_ = false;
  distance_ = 0.0;
}

void Approach::observe(const Eigen::Vector3d& tip, const Eigen::Vector3d& handle, const SceneParams& p,
                       bool judge_entry) {
  if (path_.empty() || (tip - path_.back().x).norm() > 1e-9) {
    const double s = path_.empty() ? 0.0 : path_.back().s + (tip - path_.back().x).norm();
    path_.push_back({tip, s});
    while (path_.size() > 2 && path_.back().s - path_[1].s >= p.approach_length) path_.pop_front();
  }
  distance_ = (tip - handle).norm();
  const bool at = distance_ <= p.grasp_radius;
  if (at && !at_) above_ = judge_entry && came_down(handle.z(), p);
  if (!at) above_ = false;
  at_ = at;
}

bool Approach::came_down(double handle_z, const SceneParams& p) const {
  if (path_.size() < 2) return false;
  const PathPoint& entry = path_.back();
  if (entry.s - path_.front().s < p.approach_length * (1.0 - 1e-9)) return false;  // too short a path
  const double zmin = handle_z - p.approach_z_tol;
  for (const PathPoint& pt : path_)
    if (pt.x.z() < zmin) return false;
  return path_.front().x.z() - entry.x.z() >= p.approach_descent;
}

void Scene::clear_contacts() {
  contact_this_tick_ = false;
  any_contact_ = false;
  observed_ = false;
}

void Scene::add_penetration(double pen) {
  if (pen > 0.0) {
    contact_this_tick_ = true;
    any_contact_ = true;
    state_.max_penetration = std::max(state_.max_penetration, pen);
  }
  state_.in_contact = contact_this_tick_;
}

std::vector<Obstacle> Scene::obstacles() const {
  std::vector<Obstacle> out = own_obstacles();
  out.insert(out.end(), extras_.begin(), extras_.end());
  return out;
}

void Scene::set_extras(std::vector<Obstacle> extras) {
  for (std::size_t k = 0; k < extras.size(); ++k) {
    validate_obstacle(extras[k]);
    extras[k].id = kExtraIdBase + static_cast<std::int32_t>(k);
  }
  extras_ = std::move(extras);
}

double Scene::extras_penetration(const Eigen::Vector3d& c, double radius, bool hand_region) const {
  double pen = 0.0;
  for (const Obstacle& ob : extras_)
    if (!(hand_region && (ob.flags & kFlagGraspTarget))) pen = std::max(pen, radius - obstacle_distance(ob, c));
  return pen;
}

void Scene::end_tick() {
  state_.in_contact = contact_this_tick_;
  if (contact_this_tick_) ++state_.contact_ticks;
  contact_this_tick_ = false;
}

}  // namespace hoap2
