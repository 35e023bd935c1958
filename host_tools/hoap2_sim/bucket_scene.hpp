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
// while the tip stays inside. orientation_ok: the hand x-axis (the forearm direction, the hand has no
// wrist) makes an angle of at least `min_bar_angle_deg` with the bar (the palm can close around it) and is
// at most `max_elevation_deg` above the horizontal (the hand points forward/down onto the bar).
// grasp = at_handle ∧ from_above ∧ orientation_ok ∧ no contact since the last reset.
//
// The way over the rim (limb 0): over_rim latches when the tip first comes within bucket_radius +
// hand_radius of the bucket axis; rim_height is the tip's height above the rim there and rim_descent the
// tip's highest point since the reset (up to there) minus that height.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <deque>
#include <vector>

namespace hoap2 {

struct SceneParams {
  Eigen::Vector3d handle{0.10, 0.12, -0.03};
  double yaw = 1.5707963267948966;  // bar along y: across the forearm of the demonstrated grasp
  double bucket_radius = 0.04;
  double rim_drop = 0.015;
  double bucket_height = 0.06;
  double handle_length = 0.05;
  double handle_radius = 0.004;
  double hand_radius = 0.01;
  double forearm_radius = 0.01;
  int forearm_samples = 10;
  double hand_length = 0.03;  // the distal part of the forearm segment that is the hand (palm, fingers)
  double top_touch_deg = 45.0;
  double grasp_radius = 0.015;
  double approach_length = 0.03;
  double approach_descent = 0.01;
  double approach_z_tol = 0.005;
  double min_bar_angle_deg = 60.0;
  double max_elevation_deg = 20.0;
};

struct LimbPose {
  Eigen::Vector3d tip;
  Eigen::Vector3d elbow;
  Eigen::Matrix3d rotation;  // hand frame; column 0 = forearm direction
};

struct TaskState {
  Eigen::Vector3d hand = Eigen::Vector3d::Zero();
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d handle = Eigen::Vector3d::Zero();
  double handle_distance = 0.0;
  bool in_contact = false;     // contact at some internal step of the last controller tick
  std::int32_t contact_ticks = 0;
  double max_penetration = 0.0;
  bool at_handle = false;
  bool from_above = false;
  bool orientation_ok = false;
  bool grasp = false;
  bool over_rim = false;
  double rim_height = 0.0;   // m, above the rim where the tip came over it
  double rim_descent = 0.0;  // m, highest tip point before that minus rim_height
  // physics backend only (the kinematic bucket never moves): the bucket's handle point's distance from
  // where it was after the reset, the angle its axis has tilted, the largest robot–bucket contact force
  double bucket_displacement = 0.0;  // m
  double bucket_tilt = 0.0;          // rad
  double peak_contact_force = 0.0;   // N, since the reset
  // the hands judged: 1 (the bucket scene: the fields above) or 2 (tray_scene.hpp: left, right)
  int hands = 1;
  std::array<Eigen::Vector3d, 2> hand_tip{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::array<Eigen::Vector3d, 2> hand_handle{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::array<double, 2> hand_distance{0.0, 0.0};
  std::array<bool, 2> hand_at_handle{false, false};
  std::array<bool, 2> hand_from_above{false, false};
};

class BucketScene {
 public:
  explicit BucketScene(const SceneParams& p);

  // New handle pose; clears contacts, the approach history and the grasp state.
  void reset(const Eigen::Vector3d& handle, double yaw);
  // One internal step: limbs[0] is the grasping hand.
  void observe(const std::vector<LimbPose>& limbs);
  // End of a controller tick: counts the tick as a contact tick if any step of it had contact.
  void end_tick();
  const TaskState& state() const { return state_; }
  const SceneParams& params() const { return p_; }

  // Geometry (signed distances, metres; negative inside).
  double body_distance(const Eigen::Vector3d& c) const;
  Eigen::Vector3d bar_closest(const Eigen::Vector3d& c) const;
  Eigen::Vector3d bar_direction() const;

 private:
  struct PathPoint {
    Eigen::Vector3d x;
    double s;  // arc length from the reset
  };
  // How a touch of the bar by this sphere counts: hand region (a touch that begins from above is the hand
  // closing on the bar), hand region of the hand that came down onto its handle (any touch), forearm proper
  // (always a contact).
  enum class BarRule { Hand, HandAtHandle, Forearm };  // HandAtHandle: limb 0, at_handle ∧ from_above
  double sphere_contact(const Eigen::Vector3d& c, double radius, std::size_t touch_slot, BarRule rule);
  bool approach_from_above() const;
  bool orientation_ok(const Eigen::Matrix3d& r) const;

  SceneParams p_;
  TaskState state_;
  bool contact_this_tick_ = false;
  bool any_contact_ = false;
  bool observed_ = false;
  double peak_z_ = 0.0;  // highest tip z since the reset, while not yet over the rim
  std::vector<std::int8_t> touch_;  // per sphere: 0 free, 1 touching the bar from above, 2 bar contact
  std::deque<PathPoint> path_;
};

}  // namespace hoap2
