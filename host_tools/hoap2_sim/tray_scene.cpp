#include "tray_scene.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace hoap2 {
namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr std::size_t kBars = 2;
}  // namespace

TrayScene::TrayScene(const SceneParams& common, const TrayParams& tray) : p_(common), t_(tray) {
  reset(tray.center, common.yaw);
}

void TrayScene::reset(const Eigen::Vector3d& center, double yaw) {
  t_.center = center;
  yaw_ = yaw;
  state_ = TaskState{};
  state_.hands = 2;
  state_.handle = center;
  for (int k = 0; k < 2; ++k) state_.hand_handle[static_cast<std::size_t>(k)] = handle(k);
  hands_ = {};
  contact_this_tick_ = false;
  any_contact_ = false;
  observed_ = false;
  touch_.clear();
}

Eigen::Vector3d TrayScene::direction() const { return {std::cos(yaw_), std::sin(yaw_), 0.0}; }

Eigen::Vector3d TrayScene::handle(int k) const {
  return t_.center + (k == 0 ? 1.0 : -1.0) * t_.half_width * direction();
}

double TrayScene::tray_distance(const Eigen::Vector3d& c) const {
  const Eigen::Vector3d d = direction();
  const Eigen::Vector3d n(-d.y(), d.x(), 0.0);
  const Eigen::Vector3d mid = t_.center - Eigen::Vector3d(0.0, 0.0, t_.tray_drop + 0.5 * t_.thickness);
  const Eigen::Vector3d r = c - mid;
  const Eigen::Vector3d q(std::abs(r.dot(d)) - (t_.half_width - t_.tray_gap), std::abs(r.dot(n)) - 0.5 * t_.tray_depth,
                          std::abs(r.z()) - 0.5 * t_.thickness);
  const double outside = q.cwiseMax(0.0).norm();
  return std::min(q.maxCoeff(), 0.0) + outside;
}

Eigen::Vector3d TrayScene::bar_closest(int k, const Eigen::Vector3d& c) const {
  const Eigen::Vector3d d = direction();
  const Eigen::Vector3d h = handle(k);
  const double s = std::clamp((c - h).dot(d), -0.5 * p_.handle_length, 0.5 * p_.handle_length);
  return h + s * d;
}

double TrayScene::sphere_contact(const Eigen::Vector3d& c, double radius, std::size_t slot, int hand) {
  double pen = std::max(radius - tray_distance(c), 0.0);  // the tray: a contact for every sphere
  for (std::size_t b = 0; b < kBars; ++b) {
    const int bar = static_cast<int>(b);
    const Eigen::Vector3d k = bar_closest(bar, c);
    const double dist = (c - k).norm();
    const double bar_pen = radius + p_.handle_radius - dist;
    std::int8_t& touch = touch_[slot * kBars + b];
    if (bar_pen > 0.0) {
      if (touch == 0) {  // a new touch of the bar: classified once, for as long as it lasts
        bool grasping = false;
        if (hand >= 0) {
          const double nz = dist > 1e-12 ? (c - k).z() / dist : -1.0;  // engulfed at first touch: not from above
          const bool own = hand == bar && hands_[b].at && hands_[b].above;  // came down onto its own bar
          grasping = nz >= std::cos(p_.top_touch_deg * kDeg) || own;
        }
        touch = grasping ? 1 : 2;
      }
      if (touch == 2) pen = std::max(pen, bar_pen);
    } else {
      touch = 0;
    }
  }
  return pen;
}

bool TrayScene::approach_from_above(const Hand& h, int k) const {
  if (h.path.size() < 2) return false;
  const PathPoint& entry = h.path.back();
  if (entry.s - h.path.front().s < p_.approach_length * (1.0 - 1e-9)) return false;  // too short a path
  const double zmin = handle(k).z() - p_.approach_z_tol;
  for (const PathPoint& pt : h.path)
    if (pt.x.z() < zmin) return false;
  return h.path.front().x.z() - entry.x.z() >= p_.approach_descent;
}

bool TrayScene::orientation_ok(const Eigen::Matrix3d& r) const {
  const Eigen::Vector3d u = r.col(0).normalized();
  const bool across = std::abs(u.dot(direction())) <= std::cos(p_.min_bar_angle_deg * kDeg);
  const bool not_up = u.z() <= std::sin(p_.max_elevation_deg * kDeg);
  return across && not_up;
}

void TrayScene::observe(const std::vector<LimbPose>& limbs) {
  if (limbs.empty()) return;
  const std::size_t judged = std::min<std::size_t>(limbs.size(), 2);
  bool orientation = judged == 2;
  for (std::size_t k = 0; k < judged; ++k) {
    Hand& h = hands_[k];
    const Eigen::Vector3d& tip = limbs[k].tip;
    if (h.path.empty() || (tip - h.path.back().x).norm() > 1e-9) {
      const double s = h.path.empty() ? 0.0 : h.path.back().s + (tip - h.path.back().x).norm();
      h.path.push_back({tip, s});
      while (h.path.size() > 2 && h.path.back().s - h.path[1].s >= p_.approach_length) h.path.pop_front();
    }
    const int bar = static_cast<int>(k);
    const double dist = (tip - handle(bar)).norm();
    const bool at = dist <= p_.grasp_radius;
    if (at && !h.at) h.above = observed_ && approach_from_above(h, bar);
    if (!at) h.above = false;
    h.at = at;
    state_.hand_tip[k] = tip;
    state_.hand_distance[k] = dist;
    state_.hand_at_handle[k] = at;
    state_.hand_from_above[k] = h.above;
    orientation = orientation && orientation_ok(limbs[k].rotation);
  }

  const std::size_t per_limb = static_cast<std::size_t>(p_.forearm_samples) + 2;
  touch_.resize(per_limb * limbs.size() * kBars, 0);
  double pen = 0.0;
  for (std::size_t l = 0; l < limbs.size(); ++l) {
    const LimbPose& limb = limbs[l];
    const int hand = l < judged ? static_cast<int>(l) : 2;  // a limb beyond the two: its hand never grasps
    pen = std::max(pen, sphere_contact(limb.tip, p_.hand_radius, l * per_limb, hand));
    for (int s = 0; s <= p_.forearm_samples; ++s) {
      const double a = p_.forearm_samples > 0 ? static_cast<double>(s) / p_.forearm_samples : 1.0;
      const Eigen::Vector3d c = limb.elbow + a * (limb.tip - limb.elbow);
      const bool forearm_proper = (limb.tip - c).norm() >= p_.hand_length;
      pen = std::max(pen, sphere_contact(c, p_.forearm_radius, l * per_limb + 1 + static_cast<std::size_t>(s),
                                         forearm_proper ? -1 : hand));
    }
  }
  if (pen > 0.0) {
    contact_this_tick_ = true;
    any_contact_ = true;
    state_.max_penetration = std::max(state_.max_penetration, pen);
  }
  state_.hand = limbs.front().tip;
  state_.rotation = limbs.front().rotation;
  state_.handle_distance = std::max(state_.hand_distance[0], judged == 2 ? state_.hand_distance[1] : std::numeric_limits<double>::infinity());
  state_.at_handle = judged == 2 && state_.hand_at_handle[0] && state_.hand_at_handle[1];
  state_.from_above = judged == 2 && state_.hand_from_above[0] && state_.hand_from_above[1];
  state_.orientation_ok = orientation;
  state_.in_contact = contact_this_tick_;
  state_.grasp = state_.at_handle && state_.from_above && !any_contact_;
  observed_ = true;
}

void TrayScene::end_tick() {
  state_.in_contact = contact_this_tick_;
  if (contact_this_tick_) ++state_.contact_ticks;
  contact_this_tick_ = false;
}

}  // namespace hoap2
