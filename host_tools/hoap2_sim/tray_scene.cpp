#include "tray_scene.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace hoap2 {
namespace {
constexpr std::size_t kBars = 2;
}  // namespace

TrayScene::TrayScene(const SceneParams& common, const TrayParams& tray)
    : Scene(tray.center, common.yaw), p_(common), t_(tray) {
  reset(tray.center, common.yaw);
}

void TrayScene::reset(const Eigen::Vector3d& center, double yaw) {
  t_.center = center;
  yaw_ = yaw;
  for (std::size_t k = 0; k < kBars; ++k) {
    const Eigen::Vector3d h = t_.center + (k == 0 ? 1.0 : -1.0) * t_.half_width * direction();
    bars_[k] = HandleBar{h, direction(), p_.handle_length, p_.handle_radius};
  }
  state_ = TaskState{};
  state_.hands = 2;
  state_.handle = center;
  for (int k = 0; k < 2; ++k) state_.hand_handle[static_cast<std::size_t>(k)] = handle(k);
  for (Approach& a : hands_) a.clear();
  clear_contacts();
  touch_.clear();
}

Eigen::Vector3d TrayScene::direction() const { return {std::cos(yaw_), std::sin(yaw_), 0.0}; }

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

std::vector<Obstacle> TrayScene::own_obstacles() const {
  Obstacle tray;
  tray.id = 1;
  tray.shape = Shape::Box;
  tray.p = t_.center - Eigen::Vector3d(0.0, 0.0, t_.tray_drop + 0.5 * t_.thickness);
  tray.size = {t_.half_width - t_.tray_gap, 0.5 * t_.tray_depth, 0.5 * t_.thickness};
  tray.yaw = yaw_;
  return {tray, bars_[0].obstacle(2), bars_[1].obstacle(3)};
}

void TrayScene::observe(const std::vector<LimbPose>& limbs) {
  if (limbs.empty()) return;
  const std::size_t judged = std::min<std::size_t>(limbs.size(), 2);
  bool orientation = judged == 2;
  for (std::size_t k = 0; k < judged; ++k) {
    Approach& h = hands_[k];
    h.observe(limbs[k].tip, bars_[k].h, p_, observed_);
    state_.hand_tip[k] = limbs[k].tip;
    state_.hand_distance[k] = h.distance();
    state_.hand_at_handle[k] = h.at();
    state_.hand_from_above[k] = h.above();
    orientation = orientation && bars_[k].orientation_ok(limbs[k].forearm, p_);
  }

  const std::size_t per_limb = spheres_per_limb(p_);
  touch_.resize(per_limb * limbs.size() * kBars, 0);
  double pen = 0.0;
  for (std::size_t l = 0; l < limbs.size(); ++l) {
    // limb l's hand region closes on bar l once that hand has come down onto it (a limb beyond the two
    // judged hands never grasps)
    for_each_limb_sphere(p_, limbs[l], [&](const Eigen::Vector3d& c, double r, std::size_t slot, bool hand_region) {
      double p = std::max(r - tray_distance(c), 0.0);  // the tray: a contact for every sphere
      for (std::size_t b = 0; b < kBars; ++b) {
        const bool closing = l == b && l < judged && hands_[b].at() && hands_[b].above();
        p = std::max(p, bars_[b].touch(c, r, hand_region, closing, p_.top_touch_deg,
                                       touch_[(l * per_limb + slot) * kBars + b]));
      }
      p = std::max(p, extras_penetration(c, r, hand_region));  // extra objects: a contact for every sphere
      pen = std::max(pen, p);
    });
  }
  add_penetration(pen);
  state_.hand = limbs.front().tip;
  state_.rotation = limbs.front().rotation;
  state_.handle_distance = std::max(state_.hand_distance[0], judged == 2 ? state_.hand_distance[1] : std::numeric_limits<double>::infinity());
  state_.at_handle = judged == 2 && state_.hand_at_handle[0] && state_.hand_at_handle[1];
  state_.from_above = judged == 2 && state_.hand_from_above[0] && state_.hand_from_above[1];
  state_.orientation_ok = orientation;
  state_.grasp = state_.at_handle && state_.from_above && !any_contact_;
  observed_ = true;
}

}  // namespace hoap2
