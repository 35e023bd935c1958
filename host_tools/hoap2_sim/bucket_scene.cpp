#include "bucket_scene.hpp"

#include <algorithm>
#include <cmath>

namespace hoap2 {
namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
}

BucketScene::BucketScene(const SceneParams& p) : p_(p) { reset(p.handle, p.yaw); }

void BucketScene::reset(const Eigen::Vector3d& handle, double yaw) {
  p_.handle = handle;
  p_.yaw = yaw;
  state_ = TaskState{};
  state_.handle = handle;
  contact_this_tick_ = false;
  any_contact_ = false;
  observed_ = false;
  peak_z_ = 0.0;
  touch_.clear();
  path_.clear();
}

Eigen::Vector3d BucketScene::bar_direction() const { return {std::cos(p_.yaw), std::sin(p_.yaw), 0.0}; }

double BucketScene::body_distance(const Eigen::Vector3d& c) const {
  const double rim = p_.handle.z() - p_.rim_drop;
  const double half = 0.5 * p_.bucket_height;
  const double zc = rim - half;
  const double dr = std::hypot(c.x() - p_.handle.x(), c.y() - p_.handle.y()) - p_.bucket_radius;
  const double dz = std::abs(c.z() - zc) - half;
  const double outside = std::hypot(std::max(dr, 0.0), std::max(dz, 0.0));
  return std::min(std::max(dr, dz), 0.0) + outside;
}

Eigen::Vector3d BucketScene::bar_closest(const Eigen::Vector3d& c) const {
  const Eigen::Vector3d d = bar_direction();
  const double s = std::clamp((c - p_.handle).dot(d), -0.5 * p_.handle_length, 0.5 * p_.handle_length);
  return p_.handle + s * d;
}

double BucketScene::sphere_contact(const Eigen::Vector3d& c, double radius, std::size_t slot, BarRule rule) {
  double pen = std::max(radius - body_distance(c), 0.0);  // the bucket body: a contact for every sphere
  const Eigen::Vector3d k = bar_closest(c);
  const double dist = (c - k).norm();
  const double bar_pen = radius + p_.handle_radius - dist;
  if (bar_pen > 0.0) {
    if (touch_[slot] == 0) {  // a new touch of the bar: classified once, for as long as it lasts
      bool grasping = false;
      if (rule != BarRule::Forearm) {
        const double nz = dist > 1e-12 ? (c - k).z() / dist : -1.0;  // engulfed at first touch: not from above
        grasping = nz >= std::cos(p_.top_touch_deg * kDeg) || rule == BarRule::HandAtHandle;
      }
      touch_[slot] = grasping ? 1 : 2;
    }
    if (touch_[slot] == 2) pen = std::max(pen, bar_pen);
  } else {
    touch_[slot] = 0;
  }
  return pen;
}

bool BucketScene::approach_from_above() const {
  if (path_.size() < 2) return false;
  const PathPoint& entry = path_.back();
  if (entry.s - path_.front().s < p_.approach_length * (1.0 - 1e-9)) return false;  // too short a path
  const double zmin = p_.handle.z() - p_.approach_z_tol;
  for (const PathPoint& pt : path_)
    if (pt.x.z() < zmin) return false;
  return path_.front().x.z() - entry.x.z() >= p_.approach_descent;
}

bool BucketScene::orientation_ok(const Eigen::Matrix3d& r) const {
  const Eigen::Vector3d u = r.col(0).normalized();
  const bool across = std::abs(u.dot(bar_direction())) <= std::cos(p_.min_bar_angle_deg * kDeg);
  const bool not_up = u.z() <= std::sin(p_.max_elevation_deg * kDeg);
  return across && not_up;
}

void BucketScene::observe(const std::vector<LimbPose>& limbs) {
  if (limbs.empty()) return;
  // the grasping hand first: its approach decides how its touches of the bar count
  const LimbPose& hand = limbs.front();
  if (path_.empty() || (hand.tip - path_.back().x).norm() > 1e-9) {
    const double s = path_.empty() ? 0.0 : path_.back().s + (hand.tip - path_.back().x).norm();
    path_.push_back({hand.tip, s});
    while (path_.size() > 2 && path_.back().s - path_[1].s >= p_.approach_length) path_.pop_front();
  }
  if (!state_.over_rim) {
    const double z = hand.tip.z();
    peak_z_ = observed_ ? std::max(peak_z_, z) : z;
    const double radial = std::hypot(hand.tip.x() - p_.handle.x(), hand.tip.y() - p_.handle.y());
    if (radial <= p_.bucket_radius + p_.hand_radius) {
      state_.over_rim = true;
      state_.rim_height = z - (p_.handle.z() - p_.rim_drop);
      state_.rim_descent = peak_z_ - z;
    }
  }
  state_.hand = hand.tip;
  state_.rotation = hand.rotation;
  state_.handle_distance = (hand.tip - p_.handle).norm();
  const bool at = state_.handle_distance <= p_.grasp_radius;
  if (at && !state_.at_handle) state_.from_above = observed_ && approach_from_above();
  if (!at) state_.from_above = false;
  state_.at_handle = at;
  state_.orientation_ok = orientation_ok(hand.rotation);

  const std::size_t per_limb = static_cast<std::size_t>(p_.forearm_samples) + 2;
  touch_.resize(per_limb * limbs.size(), 0);
  double pen = 0.0;
  for (std::size_t l = 0; l < limbs.size(); ++l) {
    const LimbPose& limb = limbs[l];
    // the hand region (hand sphere, forearm samples within hand_length of the tip: palm and fingers) may
    // touch the bar it grasps: a touch that begins from above, or once the hand has come down onto its
    // handle, is the hand closing on the bar; the forearm proper touching the bar is always a contact
    const BarRule rule = (l == 0 && state_.at_handle && state_.from_above) ? BarRule::HandAtHandle : BarRule::Hand;
    pen = std::max(pen, sphere_contact(limb.tip, p_.hand_radius, l * per_limb, rule));
    for (int k = 0; k <= p_.forearm_samples; ++k) {
      const double a = p_.forearm_samples > 0 ? static_cast<double>(k) / p_.forearm_samples : 1.0;
      const Eigen::Vector3d c = limb.elbow + a * (limb.tip - limb.elbow);
      const bool forearm_proper = (limb.tip - c).norm() >= p_.hand_length;
      pen = std::max(pen, sphere_contact(c, p_.forearm_radius, l * per_limb + 1 + static_cast<std::size_t>(k),
                                         forearm_proper ? BarRule::Forearm : rule));
    }
  }
  if (pen > 0.0) {
    contact_this_tick_ = true;
    any_contact_ = true;
    state_.max_penetration = std::max(state_.max_penetration, pen);
  }
  state_.in_contact = contact_this_tick_;
  state_.grasp = state_.at_handle && state_.from_above && state_.orientation_ok && !any_contact_;
  observed_ = true;
}

void BucketScene::end_tick() {
  state_.in_contact = contact_this_tick_;
  if (contact_this_tick_) ++state_.contact_ticks;
  contact_this_tick_ = false;
}

}  // namespace hoap2
