// The bucket scene of the paper's grasping experiment (§5.2), chest frame, metres.
//
// Geometry. The handle point h is the grasp point. The handle is a horizontal bar of length
// `handle_length` through h along d = (cos yaw, sin yaw, 0), modelled as a capsule of radius
// `handle_radius`. The bucket body is a solid vertical cylinder of radius `bucket_radius` whose axis
// passes through h, whose top (the rim) lies `rim_drop` below h and whose height is `bucket_height`.
//
// Contact. Each limb (one per end-effector) is a hand sphere (radius `hand_radius` at the tip) and a
// forearm (segment elbow → tip, sampled at `forearm_samples` + 1 points, spheres of `forearm_radius`).
// Any sphere that penetrates the bucket body (the cylinder volume below the rim) is in contact. The bar is
// what the hand grasps: the hand region — the hand sphere and the forearm samples within `hand_length` of
// the tip (palm and fingers) — may touch it. A touch of the bar is classified when it begins and keeps its
// class while it lasts: by the hand region of the grasping hand (limb 0) once it has come down onto its
// handle (at_handle ∧ from_above, below), or by any hand region with the contact normal within
// `top_touch_deg` of +z (coming down onto the bar), it is the hand closing on the bar and no contact; by a
// hand region otherwise (from the side or below) it is a contact; by the forearm proper it is always a
// contact. So a hand that sits on its handle after a grasp rests there without contact, and a hand that
// runs into the bar from the side or arrives at it from below is in contact.
//
// Grasp (limb 0 only). at_handle: |tip − h| ≤ grasp_radius. from_above: evaluated when the tip enters
// that sphere, over the last `approach_length` of hand path (arc length) ending at the entry point: every
// point at least h_z − approach_z_tol high, and a net descent of at least `approach_descent`; latched
// while the tip stays inside. orientation_ok: the limb's direction (LimbPose::forearm: the Hoap2's hand
// x-axis, the forearm direction, its hand has no wrist; a 7-DOF arm's tool axis) makes an angle of at
// least `min_bar_angle_deg` with the bar (the palm can close around it) and is at most
// `max_elevation_deg` above the horizontal (the hand points forward/down onto the bar).
// grasp = at_handle ∧ from_above ∧ orientation_ok ∧ no contact since the last reset.
//
// The way over the rim (limb 0): over_rim latches when the tip first comes within bucket_radius +
// hand_radius of the bucket axis; rim_height is the tip's height above the rim there and rim_descent the
// tip's highest point since the reset (up to there) minus that height.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "scene.hpp"

namespace hoap2 {

class BucketScene final : public Scene {
 public:
  explicit BucketScene(const SceneParams& p);

  // New handle pose; clears contacts, the approach history and the grasp state.
  void reset(const Eigen::Vector3d& handle, double yaw) override;
  // One internal step: limbs[0] is the grasping hand.
  void observe(const std::vector<LimbPose>& limbs) override;
  // Closed: from the first step with the grasp flag on (or the tip within the grasp radius of the handle: the
  // hand closes around the bar), the bucket (body and bar) moves with the hand tip,
  // rigidly in position (its handle at the offset to the tip it had then), upright; opened: it stays where it
  // is. Reset opens the hand.
  void set_gripper(bool close) override;
  const char* name() const override { return "bucket"; }
  int hands() const override { return 1; }
  // The body (id 1: a cylinder, base centre (h_x, h_y, h_z − rim_drop − bucket_height), r = bucket_radius,
  // H = bucket_height) and the handle bar (id 2: a capsule h ± handle_length/2 · d, radius handle_radius, a
  // grasp target) None while the hand holds the bucket: then it moves with the arm.
  std::vector<Obstacle> own_obstacles() const override;
  static constexpr int kObjects = 2;
  const SceneParams& params() const { return p_; }

  // Geometry (signed distances, metres; negative inside).
  double body_distance(const Eigen::Vector3d& c) const;
  const HandleBar& bar() const { return bar_; }

 private:
  SceneParams p_;
  HandleBar bar_;
  Approach approach_;
  double peak_z_ = 0.0;  // highest tip z since the reset, while not yet over the rim
  bool closed_ = false;
  Eigen::Vector3d hold_offset_ = Eigen::Vector3d::Zero();  // handle − tip while held
  Eigen::Vector3d reset_handle_ = Eigen::Vector3d::Zero();
  std::vector<std::int8_t> touch_;  // per sphere: 0 free, 1 touching the bar from above, 2 bar contact
};

}  // namespace hoap2
