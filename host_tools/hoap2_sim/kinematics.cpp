#include "kinematics.hpp"

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace hoap2 {
namespace {

using nlohmann::json;

Eigen::Vector3d vec3(const json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3) throw std::runtime_error(what + " is not a 3-vector");
  Eigen::Vector3d v;
  for (int k = 0; k < 3; ++k) v[k] = j.at(static_cast<std::size_t>(k)).get<double>();
  if (!v.allFinite()) throw std::runtime_error(what + " is not finite");
  return v;
}

// URDF's fixed-axis roll, pitch, yaw: Rz(yaw)·Ry(pitch)·Rx(roll)
Eigen::Matrix3d rpy_rotation(const Eigen::Vector3d& rpy) {
  return (Eigen::AngleAxisd(rpy[2], Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rpy[1], Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy[0], Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// The unit direction of a tip offset: exactly ±x, ±y or ±z for a tip on a coordinate axis, +x at the origin.
Eigen::Vector3d forearm_direction(const Eigen::Vector3d& tip) {
  int nonzero = 0;
  int axis = 0;
  for (int k = 0; k < 3; ++k)
    if (tip[k] != 0.0) {
      ++nonzero;
      axis = k;
    }
  if (nonzero == 0) return Eigen::Vector3d::UnitX();
  if (nonzero == 1) return (tip[axis] > 0.0 ? 1.0 : -1.0) * Eigen::Vector3d::Unit(axis);
  return tip.normalized();
}

// The robot of a description file: `robot`, or with `robot` empty "hoap2" if the file has it, else the file's only
// robot. Throws naming what the file has.
std::string pick_robot(const json& robots, const std::string& robot) {
  std::string known;
  for (auto it = robots.begin(); it != robots.end(); ++it) known += (known.empty() ? "" : ", ") + it.key();
  if (!robot.empty()) {
    if (!robots.contains(robot)) throw std::runtime_error("unknown robot '" + robot + "'; the file has: " + known);
    return robot;
  }
  if (robots.contains("hoap2")) return "hoap2";
  if (robots.size() == 1) return robots.begin().key();
  throw std::runtime_error("the file has " + std::to_string(robots.size()) + " robots (" + known +
                           "): name one with --robot");
}

}  // namespace

Kinematics Kinematics::load(const std::string& path, const std::string& robot) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": robot description file not found");
  json doc;
  try {
    in >> doc;
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": not valid JSON (" + e.what() + ")");
  }
  try {
    if (doc.value("format", std::string()) != "dsmod-robot-1")
      throw std::runtime_error("not a dsmod robot description (format dsmod-robot-1)");
    const json& robots = doc.at("robots");
    const std::string name = pick_robot(robots, robot);
    const json& d = robots.at(name);
    Kinematics k;
    k.name_ = name;
    const double margin = d.value("limit_margin", 0.01);
    int index = 0;
    for (const json& jj : d.at("joints")) {
      Joint j;
      const std::string what = "joint " + std::to_string(index);
      j.name = jj.at("name").get<std::string>();
      j.parent = jj.at("parent").get<int>();
      if (j.parent < -1 || j.parent >= index)
        throw std::runtime_error(what + " has parent " + std::to_string(j.parent) +
                                 "; parents must precede children");
      j.translation = vec3(jj.at("translation"), what + " translation");
      if (jj.contains("rpy")) j.fixed = rpy_rotation(vec3(jj.at("rpy"), what + " rpy"));
      const Eigen::Vector3d axis = vec3(jj.at("axis"), what + " axis");
      if (axis.norm() < 1e-9) throw std::runtime_error(what + " has a zero axis");
      j.axis = axis.normalized();
      j.lower = jj.at("lower").get<double>();
      j.upper = jj.at("upper").get<double>();
      j.vmax = jj.value("vmax", 5.0);
      if (!(j.upper - j.lower > 2.0 * margin)) throw std::runtime_error(what + " range narrower than twice the margin");
      if (!(j.vmax > 0.0) || !std::isfinite(j.vmax)) throw std::runtime_error(what + " vmax must be positive");
      k.joints_.push_back(j);
      ++index;
    }
    if (k.joints_.empty()) throw std::runtime_error("robot '" + robot + "' has no joints");
    for (const json& ee : d.value("effectors", json::array())) {
      Effector e;
      e.name = ee.at("name").get<std::string>();
      e.joint = ee.at("joint").get<int>();
      if (e.joint < 0 || e.joint >= k.joints()) throw std::runtime_error("end-effector " + e.name + " on a missing joint");
      e.tip = vec3(ee.at("tip"), "end-effector " + e.name + " tip");
      if (ee.contains("rpy")) e.tool = rpy_rotation(vec3(ee.at("rpy"), "end-effector " + e.name + " rpy"));
      e.forearm = forearm_direction(e.tip);
      k.effectors_.push_back(e);
    }
    k.rest_ = Eigen::VectorXd::Zero(k.joints());
    if (d.contains("rest")) {
      const json& r = d.at("rest");
      if (!r.is_array() || static_cast<int>(r.size()) != k.joints())
        throw std::runtime_error("rest posture has the wrong number of angles");
      for (int i = 0; i < k.joints(); ++i) k.rest_[i] = r.at(static_cast<std::size_t>(i)).get<double>();
    }
    return k;
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": robot '" + (robot.empty() ? std::string("(default)") : robot) + "': " +
                             e.what());
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    if (msg.rfind(path, 0) == 0) throw;
    throw std::runtime_error(path + ": " + msg);
  }
}

Eigen::VectorXd Kinematics::lower() const {
  Eigen::VectorXd v(joints());
  for (int i = 0; i < joints(); ++i) v[i] = joint(i).lower;
  return v;
}

Eigen::VectorXd Kinematics::upper() const {
  Eigen::VectorXd v(joints());
  for (int i = 0; i < joints(); ++i) v[i] = joint(i).upper;
  return v;
}

Eigen::VectorXd Kinematics::vmax() const {
  Eigen::VectorXd v(joints());
  for (int i = 0; i < joints(); ++i) v[i] = joint(i).vmax;
  return v;
}

Frames Kinematics::frames(const Eigen::VectorXd& q) const {
  if (q.size() != joints()) throw std::invalid_argument("posture has the wrong number of angles");
  Frames f;
  f.joint.reserve(joints_.size());
  for (int i = 0; i < joints(); ++i) {
    const Joint& j = joint(i);
    const Eigen::Isometry3d parent =
        j.parent < 0 ? Eigen::Isometry3d::Identity() : f.joint[static_cast<std::size_t>(j.parent)];
    Eigen::Isometry3d t = parent * Eigen::Translation3d(j.translation);
    t.linear() = t.linear() * j.fixed;
    f.joint.push_back(t * Eigen::AngleAxisd(q[i], j.axis));
  }
  return f;
}

Eigen::Vector3d Kinematics::hand(const Frames& f, int e) const {
  const Effector& eff = effector(e);
  return f.joint[static_cast<std::size_t>(eff.joint)] * eff.tip;
}

Eigen::Vector3d Kinematics::wrist_base(const Frames& f, int e) const {
  return f.joint[static_cast<std::size_t>(effector(e).joint)].translation();
}

Eigen::Matrix3d Kinematics::hand_rotation(const Frames& f, int e) const {
  return f.joint[static_cast<std::size_t>(effector(e).joint)].linear();
}

Eigen::Matrix3d Kinematics::tool_rotation(const Frames& f, int e) const {
  return f.joint[static_cast<std::size_t>(effector(e).joint)].linear() * effector(e).tool;
}

LimbPose Kinematics::limb(const Frames& f, int e) const {
  const Eigen::Matrix3d r = hand_rotation(f, e);
  return {hand(f, e), wrist_base(f, e), r, r * effector(e).forearm};
}

Eigen::VectorXd Kinematics::fk(const Eigen::VectorXd& q) const {
  const Frames f = frames(q);
  Eigen::VectorXd x(3 * effectors());
  for (int e = 0; e < effectors(); ++e) x.segment<3>(3 * e) = hand(f, e);
  return x;
}

}  // namespace hoap2
