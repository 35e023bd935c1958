// The task scene of the joint server, as one interface (Scene) that both backends hold: what the limbs meet,
// how a touch counts, and the judgement of the grasp. Chest frame, metres. Two scenes implement it:
// BucketScene (bucket_scene.hpp, one hand) and TrayScene (tray_scene.hpp, two hands).
//
// Per internal step the plant calls observe(limbs) with one LimbPose per end-effector; at the end of a
// controller tick end_tick() closes the tick's contact accounting; reset(pose, yaw) puts the scene at a new
// pose (the bucket's handle point, the tray's centre) and clears contacts and the judgement.
//
// The pieces both scenes share are here, written once:
// * the scene → robot map: a limb is a hand sphere (radius `hand_radius` at the tip, slot 0) and a forearm
//   (segment elbow → tip sampled at `forearm_samples` + 1 points, spheres of `forearm_radius`, slots 1..);
//   the hand region is the hand sphere and the samples within `hand_length` of the tip (palm and fingers);
// * a handle bar (HandleBar): a horizontal capsule of length `handle_length`, radius `handle_radius`,
//   through its handle point h along d; how a sphere's touch of it counts (classified when it begins, kept
//   while it lasts: by a hand region whose hand has come down onto this bar, or with the contact normal
//   within `top_touch_deg` of +z, the hand closing on the bar and no contact; otherwise a contact); the grasp
//   orientation against it;
// * the approach of a hand to its handle (Approach): at_handle (tip within `grasp_radius` of h) and
//   from_above (decided when the tip enters that sphere, over the last `approach_length` of its path: every
//   point at least h_z − `approach_z_tol` high and a net descent of at least `approach_descent`; latched
//   while the tip stays inside);
// * the contact accounting: in_contact (some step of the last tick), contact_ticks, max_penetration, and
//   whether there was any contact since the reset;
// * the extra objects (`--obstacle`, set_extras): contact geometry for every sphere, like the bucket body (a
//   sphere that penetrates one is in contact: the run has contact and no grasp); one flagged as a grasp
//   target (`:grasp`) is, like a handle bar, what the hand closes on: the hand region may touch it, the
//   forearm proper may not;
// * obstacles(): the scene's geometry as obstacle records (obstacle.hpp, the fields of dsm.obstacles_t), the
//   scene's own objects (ids from 1, in a fixed order) then the extras (ids kExtraIdBase + k), at the pose of
//   the last reset.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

#include "obstacle.hpp"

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
  Eigen::Vector3d elbow;     // the origin of the tip's joint frame (the Hoap2's elbow, a 7-DOF arm's last joint)
  Eigen::Matrix3d rotation;  // that joint frame (the Hoap2: column 0 = forearm direction)
  Eigen::Vector3d forearm;   // the limb's direction: rotation · the unit tip offset (Kinematics::limb)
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
  bool held = false;  // the bucket hangs from the closed hand (attached at a grasp, released when it opens)
  Eigen::Vector3d bucket_handle = Eigen::Vector3d::Zero();  // the handle point now (handle: where it was reset)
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

// The scene → robot map: calls f(centre, radius, slot, hand_region) for each sphere of the limb, the hand
// sphere (slot 0) and the forearm samples elbow → tip (slots 1 .. forearm_samples + 1).
inline std::size_t spheres_per_limb(const SceneParams& p) { return static_cast<std::size_t>(p.forearm_samples) + 2; }

template <typename F>
void for_each_limb_sphere(const SceneParams& p, const LimbPose& limb, F&& f) {
  f(limb.tip, p.hand_radius, std::size_t{0}, true);
  for (int k = 0; k <= p.forearm_samples; ++k) {
    const double a = p.forearm_samples > 0 ? static_cast<double>(k) / p.forearm_samples : 1.0;
    const Eigen::Vector3d c = limb.elbow + a * (limb.tip - limb.elbow);
    const bool hand_region = !((limb.tip - c).norm() >= p.hand_length);  // the forearm proper lies behind it
    f(c, p.forearm_radius, 1 + static_cast<std::size_t>(k), hand_region);
  }
}

// A handle bar: the segment h ± length/2 · d (d horizontal, unit), a capsule of the given radius.
struct HandleBar {
  Eigen::Vector3d h = Eigen::Vector3d::Zero();
  Eigen::Vector3d d = Eigen::Vector3d::UnitX();
  double length = 0.0;
  double radius = 0.0;

  Eigen::Vector3d closest(const Eigen::Vector3d& c) const;
  // The bar's share of the penetration of a sphere (centre c, radius r): 0 when it does not touch the bar or
  // the touch is the hand closing on it, else the depth. `touch` is the sphere's state for this bar (0 free,
  // 1 the hand closing on it, 2 contact), classified when a touch begins: by a hand region (hand_region) whose
  // hand came down onto this bar (closing), or with the contact normal within top_touch_deg of +z, closing.
  double touch(const Eigen::Vector3d& c, double r, bool hand_region, bool closing, double top_touch_deg,
               std::int8_t& touch) const;
  // The grasp orientation against this bar: the limb's direction (LimbPose::forearm: the Hoap2's forearm, the
  // tool axis of an arm whose tip lies on it) at least min_bar_angle_deg from the bar and at most
  // max_elevation_deg above the horizontal.
  bool orientation_ok(const Eigen::Vector3d& forearm, const SceneParams& p) const;
  // The bar as an obstacle record: a capsule from h − length/2 · d to h + length/2 · d, a grasp target.
  Obstacle obstacle(std::int32_t id) const;
};

// The approach of one hand to its handle point (see the header comment).
class Approach {
 public:
  void clear();
  // One internal step: the tip, the handle point; `judge_entry` false before the first observation since the
  // reset (a tip that starts inside the sphere did not come down from above).
  void observe(const Eigen::Vector3d& tip, const Eigen::Vector3d& handle, const SceneParams& p, bool judge_entry);
  bool at() const { return at_; }
  bool above() const { return above_; }
  double distance() const { return distance_; }

 private:
  struct PathPoint {
    Eigen::Vector3d x;
    double s;  // arc length from the reset
  };
  bool came_down(double handle_z, const SceneParams& p) const;

  std::deque<PathPoint> path_;
  bool at_ = false;
  bool above_ = false;
  double distance_ = 0.0;
};

class Scene {
 public:
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;
  virtual ~Scene() = default;

  // New pose of the scene (bucket: the handle point and the bar's yaw; tray: the centre and the yaw of the
  // right → left direction); clears contacts, the approach histories and the judgement.
  virtual void reset(const Eigen::Vector3d& pose, double yaw) = 0;
  // The hand closes or opens (plant.hpp, gripper); a scene with nothing to hold ignores it.
  virtual void set_gripper(bool close) { (void)close; }
  // One internal step: one limb per end-effector (limbs[0] the first hand).
  virtual void observe(const std::vector<LimbPose>& limbs) = 0;
  // End of a controller tick: counts the tick as a contact tick if any step of it had contact.
  void end_tick();
  const TaskState& state() const { return state_; }

  virtual const char* name() const = 0;  // "bucket", "tray"
  virtual int hands() const = 0;         // hands the scene judges (a robot needs at least as many)

  // The scene's geometry: its own objects (own_obstacles) then the extras.
  std::vector<Obstacle> obstacles() const;
  virtual std::vector<Obstacle> own_obstacles() const = 0;
  // Extra objects (contact geometry for every sphere); their ids become kExtraIdBase + k. Throws
  // std::invalid_argument (one line) for an invalid one.
  void set_extras(std::vector<Obstacle> extras);
  const std::vector<Obstacle>& extras() const { return extras_; }
  const Eigen::Vector3d& initial_pose() const { return initial_pose_; }  // the pose it was made with
  double initial_yaw() const { return initial_yaw_; }

 protected:
  Scene(const Eigen::Vector3d& pose, double yaw) : initial_pose_(pose), initial_yaw_(yaw) {}
  void clear_contacts();            // at a reset
  void add_penetration(double pen);  // one step's deepest penetration (0: no contact)
  // The deepest penetration of a sphere into an extra object (0 without extras; a hand-region sphere ignores
  // the grasp targets).
  double extras_penetration(const Eigen::Vector3d& c, double radius, bool hand_region) const;

  TaskState state_;
  bool contact_this_tick_ = false;
  bool any_contact_ = false;  // since the reset
  bool observed_ = false;     // a step observed since the reset

 private:
  Eigen::Vector3d initial_pose_;
  double initial_yaw_;
  std::vector<Obstacle> extras_;
};

}  // namespace hoap2
