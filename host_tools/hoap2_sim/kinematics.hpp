// Robot description (host_tools/dsmod/core/robots/hoap2.json) and forward kinematics, computed with Eigen independently
// of the Python tools; the composition rule is docs/numerics.md §4:
//   T_i = T_parent(i) · Translation(trans_i) · Rpy(rpy_i) · AngleAxis(θ_i, axis_i),   p_e = T_joint(e) · tip_e,
// with URDF's frames: rpy (optional, default 0) the fixed rotation of the joint frame, Rz(yaw)·Ry(pitch)·Rx(roll),
// and the axis in the rotated frame; an end-effector's tool frame is tip_e + Rpy(rpy_e) in its joint's frame.
// (dsmod.core.robot folds the fixed rotations into base-aligned arrays instead; both give the same poses.)
#pragma once

#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "scene.hpp"

namespace hoap2 {

struct Joint {
  std::string name;
  int parent = -1;  // -1 = base; always < own index
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Matrix3d fixed = Eigen::Matrix3d::Identity();  // Rpy(rpy): the joint frame's rotation after translation
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // unit, in the joint frame (after `fixed`)
  double lower = 0.0;
  double upper = 0.0;
  double vmax = 5.0;  // rad/s
};

struct Effector {
  std::string name;
  int joint = 0;
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  Eigen::Matrix3d tool = Eigen::Matrix3d::Identity();  // tool frame orientation in the joint frame
  // the limb's direction in the joint frame: the unit tip offset (its joint's origin -> the tip; +x exactly for a
  // tip on the +x axis such as the Hoap2's forearm), +x for a tip at the joint's origin
  Eigen::Vector3d forearm = Eigen::Vector3d::UnitX();
};

// All joint frames of one posture (world = chest frame).
struct Frames {
  std::vector<Eigen::Isometry3d> joint;  // T_i
};

class Kinematics {
 public:
  // Loads robot `robot` of description file `path` (empty: "hoap2" if the file has it, else the file's only
  // robot); throws std::runtime_error("PATH: problem").
  static Kinematics load(const std::string& path, const std::string& robot);

  const std::string& name() const { return name_; }
  int joints() const { return static_cast<int>(joints_.size()); }
  int effectors() const { return static_cast<int>(effectors_.size()); }
  const Joint& joint(int i) const { return joints_.at(static_cast<std::size_t>(i)); }
  const Effector& effector(int e) const { return effectors_.at(static_cast<std::size_t>(e)); }
  const Eigen::VectorXd& rest() const { return rest_; }
  Eigen::VectorXd lower() const;
  Eigen::VectorXd upper() const;
  Eigen::VectorXd vmax() const;

  Frames frames(const Eigen::VectorXd& q) const;
  Eigen::Vector3d hand(const Frames& f, int e) const;            // p_e
  Eigen::Vector3d wrist_base(const Frames& f, int e) const;      // origin of the effector's joint (elbow)
  Eigen::Matrix3d hand_rotation(const Frames& f, int e) const;   // rotation of the effector's joint frame
  Eigen::Matrix3d tool_rotation(const Frames& f, int e) const;   // rotation of the effector's tool frame
  // the pose of limb e as the scenes see it (scene.hpp): tip, its joint's origin, that frame's rotation and the
  // limb's direction (rotation · Effector::forearm)
  LimbPose limb(const Frames& f, int e) const;
  Eigen::VectorXd fk(const Eigen::VectorXd& q) const;            // x: the effectors stacked, 3 each

 private:
  std::string name_;
  std::vector<Joint> joints_;
  std::vector<Effector> effectors_;
  Eigen::VectorXd rest_;
};

}  // namespace hoap2
