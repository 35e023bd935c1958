#include "bucket_scene.hpp"

#include <algorithm>
#include <cmath>

namespace hoap2 {

BucketScene::BucketScene(const SceneParams& p) : Scene(p.handle, p.yaw), p_(p) { reset(p.handle, p.yaw); }

void BucketScene::reset(const Eigen::Vector3d& handle, double yaw) {
  p_.handle = handle;
  p_.yaw = yaw;
  bar_ = HandleBar{handle, Eigen::Vector3d(std::cos(yaw), std::sin(yaw), 0.0), p_.handle_length, p_.handle_radius};
  state_ = TaskState{};
  state_.handle = handle;
  state_.bucket_handle = handle;
  clear_contacts();
  approach_.clear();
  peak_z_ = 0.0;
  touch_.clear();
  closed_ = false;
  reset_handle_ = handle;
}

void BucketScene::set_gripper(bool close) {
  closed_ = close;
  if (!close) state_.held = false;
}

double BucketScene::body_distance(const Eigen::Vector3d& c) const {
  const double rim = p_.handle.z() - p_.rim_drop;
  const double half = 0.5 * p_.bucket_height;
  const double zc = rim - half;
  const double dr = std::hypot(c.x() - p_.handle.x(), c.y() - p_.handle.y()) - p_.bucket_radius;
  const double dz = std::abs(c.z() - zc) - half;
  const double outside = std::hypot(std::max(dr, 0.0), std::max(dz, 0.0));
  return std::min(std::max(dr, dz), 0.0) + outside;
}

std::vector<Obstacle> BucketScene::own_obstacles() const {
  if (state_.held) return {};  // held, the bucket is part of the arm: nothing to avoid
  Obstacle body;
  body.id = 1;
  body.shape = Shape::Cylinder;
  body.p = {p_.handle.x(), p_.handle.y(), p_.handle.z() - p_.rim_drop - p_.bucket_height};
  body.size = {p_.bucket_radius, p_.bucket_height, 0.0};
  return {body, bar_.obstacle(2)};
}

void BucketScene::observe(const std::vector<LimbPose>& limbs) {
  if (limbs.empty()) return;
  // the grasping hand first: its approach decides how its touches of the bar count
  const LimbPose& hand = limbs.front();
  if (state_.held) {  // the bucket moves with the hand: handle at its offset from the tip, upright
    p_.handle = hand.tip + hold_offset_;
    bar_.h = p_.handle;
    state_.handle = p_.handle;
    state_.bucket_handle = p_.handle;
    state_.bucket_displacement = (p_.handle - reset_handle_).norm();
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
  approach_.observe(hand.tip, p_.handle, p_, observed_);
  state_.hand = hand.tip;
  state_.rotation = hand.rotation;
  state_.handle_distance = approach_.distance();
  state_.at_handle = approach_.at();
  state_.from_above = approach_.above();
  state_.orientation_ok = bar_.orientation_ok(hand.forearm, p_);

  const std::size_t per_limb = spheres_per_limb(p_);
  touch_.resize(per_limb * limbs.size(), 0);
  double pen = 0.0;
  for (std::size_t l = 0; l < limbs.size(); ++l) {
    // the hand region of the grasping hand, once it has come down onto its handle, closes on the bar
    const bool closing = l == 0 && state_.at_handle && state_.from_above;
    for_each_limb_sphere(p_, limbs[l], [&](const Eigen::Vector3d& c, double r, std::size_t slot, bool hand_region) {
      double p = std::max(r - body_distance(c), 0.0);  // the bucket body: a contact for every sphere
      p = std::max(p, bar_.touch(c, r, hand_region, closing, p_.top_touch_deg, touch_[l * per_limb + slot]));
      p = std::max(p, extras_penetration(c, r, hand_region));  // extra objects: a contact for every sphere
      pen = std::max(pen, p);
    });
  }
  add_penetration(pen);
  state_.grasp = state_.at_handle && state_.from_above && state_.orientation_ok && !any_contact_;
  if (closed_ && !state_.held && (state_.grasp || state_.at_handle)) {
    state_.held = true;
    hold_offset_ = p_.handle - hand.tip;
  }
  observed_ = true;
}

}  // namespace hoap2
