#include "physics_mujoco.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

namespace hoap2 {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Matrix3d mat3(const mjtNum* rowmajor) {
  Eigen::Matrix3d r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = rowmajor[3 * i + j];
  return r;
}

Eigen::Vector3d vec3(const mjtNum* v) { return {v[0], v[1], v[2]}; }

Eigen::Matrix3d yaw_rotation(double yaw) { return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

}  // namespace

MujocoPlant::MujocoPlant(Kinematics kin, SimConfig cfg, PhysicsParams phys)
    : kin_(std::move(kin)), cfg_(std::move(cfg)), phys_(std::move(phys)), rng_(phys_.seed) {
  const std::string& path = phys_.mjcf;
  if (path.empty()) throw std::runtime_error("--physics mujoco needs --mjcf FILE (dsmod.loop.mjcf writes one)");
  if (cfg_.steps_per_tick < 1) throw std::invalid_argument("steps per tick must be at least 1");
  if (phys_.latency_ticks < 0 || phys_.latency_ticks > 100) throw std::invalid_argument("latency must be 0..100 ticks");
  if (!(phys_.joint_noise >= 0.0) || !std::isfinite(phys_.joint_noise))
    throw std::invalid_argument("joint noise must be finite and >= 0");
  char err[1000] = "";
  m_.reset(mj_loadXML(path.c_str(), nullptr, err, static_cast<int>(sizeof err)));
  if (!m_) throw std::runtime_error(path + ": MuJoCo cannot load it: " + err);
  d_.reset(mj_makeData(m_.get()));
  if (!d_) throw std::runtime_error(path + ": MuJoCo cannot allocate its data");
  const mjModel* m = m_.get();
  if (std::abs(m->opt.timestep - cfg_.servo.dt) > 1e-12)
    throw std::runtime_error(path + ": timestep " + std::to_string(m->opt.timestep) + " s, the internal step is " +
                             std::to_string(cfg_.servo.dt) + " s");
  const auto id = [&](int type, const std::string& name, const char* what) {
    const int i = mj_name2id(m, type, name.c_str());
    if (i < 0) throw std::runtime_error(path + ": no " + what + " '" + name + "' (robot " + kin_.name() + ")");
    return i;
  };
  const int n = kin_.joints();
  for (int i = 0; i < n; ++i) {
    const std::string& name = kin_.joint(i).name;
    const int j = id(mjOBJ_JOINT, name, "joint");
    if (m->jnt_type[j] != mjJNT_HINGE) throw std::runtime_error(path + ": joint '" + name + "' is not a hinge");
    qadr_.push_back(m->jnt_qposadr[j]);
    dadr_.push_back(m->jnt_dofadr[j]);
    const int a = id(mjOBJ_ACTUATOR, name, "actuator");
    act_.push_back(a);
    const double kp = m->actuator_gainprm[a * mjNGAIN];
    const double kv = -m->actuator_biasprm[a * mjNBIAS + 2];
    if (!(kp > 0.0) || !(kv >= 0.0) || m->actuator_biasprm[a * mjNBIAS + 1] != -kp)
      throw std::runtime_error(path + ": actuator '" + name + "' is no position servo");
    kv_over_kp_.push_back(kv / kp);
    kp_.push_back(kp);
    kv_.push_back(kv);
    const bool limited = m->actuator_forcelimited[a] != 0;
    const double lo = m->actuator_forcerange[2 * a], hi = m->actuator_forcerange[2 * a + 1];
    if (limited && !(lo < 0.0 && hi > 0.0 && lo == -hi))
      throw std::runtime_error(path + ": actuator '" + name + "' has no symmetric torque limit");
    torque_max_.push_back(limited ? hi : HUGE_VAL);
    jnt_.push_back(j);
    eq_.push_back(id(mjOBJ_EQUALITY, "hold_" + name, "hold equality"));
  }
  for (int e = 0; e < kin_.effectors(); ++e) {
    site_.push_back(id(mjOBJ_SITE, kin_.effector(e).name, "end-effector site"));
    elbow_body_.push_back(m->jnt_bodyid[mj_name2id(m, mjOBJ_JOINT, kin_.joint(kin_.effector(e).joint).name.c_str())]);
  }
  if (site_.empty()) throw std::invalid_argument("robot '" + kin_.name() + "' has no end-effector");
  bucket_body_ = id(mjOBJ_BODY, "bucket", "body");
  grasp_eq_ = mj_name2id(m, mjOBJ_EQUALITY, "grasp_hold");  // optional: older models have none
  const int bj = id(mjOBJ_JOINT, "bucket", "free joint");
  if (m->jnt_type[bj] != mjJNT_FREE) throw std::runtime_error(path + ": the bucket's joint is not free");
  bucket_qadr_ = m->jnt_qposadr[bj];
  bucket_dadr_ = m->jnt_dofadr[bj];
  table_mocap_ = m->body_mocapid[id(mjOBJ_BODY, "table", "body")];
  if (table_mocap_ < 0) throw std::runtime_error(path + ": the table is not a mocap body");
  // the scene geometry the model simulates (dsmod.loop.mjcf writes it as custom numbers)
  const auto numeric = [&](const char* key) {
    const int i = id(mjOBJ_NUMERIC, std::string("dsm_") + key, "custom number");
    return m->numeric_data[m->numeric_adr[i]];
  };
  SceneParams& sp = cfg_.scene;
  sp.bucket_radius = numeric("bucket_radius");
  sp.bucket_height = numeric("bucket_height");
  sp.rim_drop = numeric("rim_drop");
  sp.handle_length = numeric("handle_length");
  sp.handle_radius = numeric("handle_radius");
  sp.hand_radius = numeric("hand_radius");
  sp.hand_length = numeric("hand_length");
  sp.forearm_radius = numeric("forearm_radius");
  table_drop_ = sp.rim_drop + sp.bucket_height;
  if (cfg_.tray) throw std::invalid_argument("the physics backend simulates the bucket scene only");
  scene_ = make_scene(cfg_);  // judged in the bucket's reset frame: the extra objects are the model's bodies
  // the extra objects (dsmod.loop.mjcf --obstacle): static bodies dsm_obstacle<k>, their records as custom
  // numbers of the same name (shape, flags, p, q, size, yaw)
  for (int k = 0;; ++k) {
    const std::string name = "dsm_obstacle" + std::to_string(k);
    const int i = mj_name2id(m, mjOBJ_NUMERIC, name.c_str());
    if (i < 0) break;
    if (m->numeric_size[i] != 12) throw std::runtime_error(path + ": custom number '" + name + "' is not 12 numbers");
    const mjtNum* v = m->numeric_data + m->numeric_adr[i];
    Obstacle ob;
    const double shape = v[0];
    if (!(shape == 1.0 || shape == 2.0 || shape == 3.0 || shape == 4.0))
      throw std::runtime_error(path + ": '" + name + "' has no shape code 1..4");
    if (!(v[1] == 0.0 || v[1] == kFlagGraspTarget)) throw std::runtime_error(path + ": '" + name + "' has unknown flags");
    ob.shape = static_cast<Shape>(static_cast<int>(shape));
    ob.flags = static_cast<std::int8_t>(v[1]);
    ob.p = vec3(v + 2);
    ob.q = vec3(v + 5);
    ob.size = vec3(v + 8);
    ob.yaw = v[11];
    ob.id = kExtraIdBase + k;
    try {
      validate_obstacle(ob);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(path + ": " + name + ": " + e.what());
    }
    extras_.push_back(ob);
    extra_body_.push_back(id(mjOBJ_BODY, name, "body"));
  }
  if (!cfg_.extras.empty()) {  // --obstacle given too: it must be what the model simulates
    bool same = cfg_.extras.size() == extras_.size();
    for (std::size_t k = 0; same && k < extras_.size(); ++k) {
      Obstacle want = cfg_.extras[k];
      want.id = extras_[k].id;
      same = want == extras_[k];
    }
    if (!same)
      throw std::runtime_error(path + ": its " + std::to_string(extras_.size()) +
                               " extra objects are not the --obstacle list (write the model with python -m "
                               "dsmod.loop.mjcf FILE --obstacle SPEC ...)");
  }
  if (static_cast<int>(scene_->own_obstacles().size() + extras_.size()) > kMaxObstacles)
    throw std::runtime_error(path + ": " + std::to_string(extras_.size()) + " extra objects: the scene and they are more than " +
                             std::to_string(kMaxObstacles) + " obstacles");
  // the bodies each joint carries (the gravity feed-forward): its body and every body below it
  for (int i = 0; i < n; ++i) {
    const int jb = m->jnt_bodyid[jnt_[static_cast<std::size_t>(i)]];
    std::vector<int> bodies;
    for (int b = 1; b < m->nbody; ++b) {
      int up = b;
      while (up > 0 && up != jb) up = m->body_parentid[up];
      if (up == jb) bodies.push_back(b);
    }
    carried_.push_back(std::move(bodies));
  }
  const PhysicsServo& sv = phys_.servo;
  if (!std::isfinite(sv.gravity_scale) || !(sv.ki >= 0.0) || !std::isfinite(sv.ki) || !(sv.i_max >= 0.0) ||
      !std::isfinite(sv.i_max) || !(sv.i_zone >= 0.0) || !std::isfinite(sv.i_zone))
    throw std::invalid_argument("servo: gravity scale must be finite, ki, i_max and i_zone finite and >= 0");
  integral_ = Eigen::VectorXd::Zero(n);
  hold_until_.assign(static_cast<std::size_t>(n), 0);
  if (cfg_.start.size() == 0) cfg_.start = kin_.rest();
  if (cfg_.start.size() != n || !cfg_.start.allFinite())
    throw std::invalid_argument("start posture: wrong number of angles or not finite");
  // one source of the kinematics: the model must be the description's
  const double fk_err = (fk(cfg_.start) - kin_.fk(cfg_.start)).cwiseAbs().maxCoeff();
  if (!(fk_err <= 1e-9))
    throw std::runtime_error(path + ": its forward kinematics differ from " + kin_.name() + "'s by " +
                             std::to_string(fk_err) + " m (made from another robot description?)");
  reset(sp.handle, sp.yaw, cfg_.start);
}

Eigen::VectorXd MujocoPlant::fk(const Eigen::VectorXd& q) {
  for (int i = 0; i < kin_.joints(); ++i) d_->qpos[qadr_[static_cast<std::size_t>(i)]] = q[i];
  mj_kinematics(m_.get(), d_.get());
  Eigen::VectorXd x(3 * kin_.effectors());
  for (int e = 0; e < kin_.effectors(); ++e) x.segment<3>(3 * e) = vec3(d_->site_xpos + 3 * site_[static_cast<std::size_t>(e)]);
  return x;
}

void MujocoPlant::pin_robot(const Eigen::VectorXd& q) {
  for (int i = 0; i < kin_.joints(); ++i) {
    const std::size_t k = static_cast<std::size_t>(i);
    d_->qpos[qadr_[k]] = q[i];
    d_->qvel[dadr_[k]] = 0.0;
    d_->ctrl[act_[k]] = q[i];
  }
}

void MujocoPlant::read_joints() {
  const int n = kin_.joints();
  q_.resize(n);
  qd_.resize(n);
  for (int i = 0; i < n; ++i) {
    q_[i] = d_->qpos[qadr_[static_cast<std::size_t>(i)]];
    qd_[i] = d_->qvel[dadr_[static_cast<std::size_t>(i)]];
  }
}

void MujocoPlant::reset(const Eigen::Vector3d& handle, double yaw, const Eigen::VectorXd& posture) {
  if (posture.size() != kin_.joints() || !posture.allFinite() || !handle.allFinite() || !std::isfinite(yaw))
    throw std::invalid_argument("reset: bad handle pose or posture");
  const Eigen::VectorXd q0 = posture.cwiseMax(kin_.lower()).cwiseMin(kin_.upper());
  mjModel* m = m_.get();
  mjData* d = d_.get();
  mj_resetData(m, d);
  for (int e = 0; e < m->neq; ++e) d->eq_active[e] = 0;
  closed_ = false;
  task_.held = false;
  d->mocap_pos[3 * table_mocap_ + 0] = handle.x();
  d->mocap_pos[3 * table_mocap_ + 1] = handle.y();
  d->mocap_pos[3 * table_mocap_ + 2] = handle.z() - table_drop_;
  mjtNum* b = d->qpos + bucket_qadr_;
  b[0] = handle.x();
  b[1] = handle.y();
  b[2] = handle.z();
  b[3] = std::cos(0.5 * yaw);
  b[4] = 0.0;
  b[5] = 0.0;
  b[6] = std::sin(0.5 * yaw);
  for (int k = 0; k < 6; ++k) d->qvel[bucket_dadr_ + k] = 0.0;
  const int settle = static_cast<int>(std::lround(phys_.settle_s / cfg_.servo.dt));
  for (int k = 0; k < settle; ++k) {  // the bucket comes to rest on the table; the robot stays where it is put
    pin_robot(q0);
    mj_step(m, d);
  }
  pin_robot(q0);
  mj_forward(m, d);
  ref_pos_ = vec3(d->xpos + 3 * bucket_body_);
  ref_rot_ = mat3(d->xmat + 9 * bucket_body_);
  cfg_.scene.handle = handle;
  cfg_.scene.yaw = yaw;
  scene_->reset(handle, yaw);
  task_ = TaskState{};
  task_.handle = handle;
  task_.bucket_handle = handle;
  pending_.clear();
  pushes_.clear();
  std::fill(hold_until_.begin(), hold_until_.end(), 0);
  contact_this_tick_ = false;
  extra_contact_ = false;
  ticks_ = 0;
  integral_.setZero();
  read_joints();
  sensed_ = q_;
  hold_here();
  observe();
}

void MujocoPlant::set_extras(const std::vector<Obstacle>& extras) {
  bool same = extras.size() == extras_.size();
  for (std::size_t k = 0; same && k < extras_.size(); ++k) {
    Obstacle want = extras[k];
    want.id = extras_[k].id;
    same = want == extras_[k];
  }
  if (!same)
    throw std::invalid_argument("physics: the extra objects are the model's bodies (" + std::to_string(extras_.size()) +
                                "); another list needs another model (a joint server started with it)");
}

Eigen::VectorXd MujocoPlant::gravity_at(const Eigen::VectorXd& q) {
  fk(q);  // the joints at q, kinematics computed
  return gravity_torque();
}

Eigen::VectorXd MujocoPlant::gravity_torque() const {
  // from the kinematics of the present state (observe() and reset() leave them in d_): for joint i,
  // −a_i · Σ_b (c_b − o_i) × m_b·g over the bodies it carries
  const mjModel* m = m_.get();
  const mjData* d = d_.get();
  const Eigen::Vector3d g = vec3(m->opt.gravity);
  Eigen::VectorXd out(kin_.joints());
  for (int i = 0; i < kin_.joints(); ++i) {
    const std::size_t k = static_cast<std::size_t>(i);
    const Eigen::Vector3d o = vec3(d->xanchor + 3 * jnt_[k]);
    const Eigen::Vector3d a = vec3(d->xaxis + 3 * jnt_[k]);
    Eigen::Vector3d moment = Eigen::Vector3d::Zero();
    for (const int b : carried_[k]) moment += (vec3(d->xipos + 3 * b) - o).cross(m->body_mass[b] * g);
    out[i] = -a.dot(moment);
  }
  return out;
}

void MujocoPlant::hold_here() {
  ref_p_ = q_;
  ref_v_ = Eigen::VectorXd::Zero(q_.size());
  ref_left_ = 0;
  pending_.clear();
}

void MujocoPlant::set_mode(Mode md) {
  if (md != mode_) hold_here();
  mode_ = md;
}

void MujocoPlant::set_reference(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::int64_t due_abs) {
  ref_p_ = p;
  ref_v_ = v;
  ref_left_ = std::max<std::int64_t>(due_abs - steps_, -cfg_.servo.extrapolate_steps);
}

void MujocoPlant::receive(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) {
  const std::int64_t spt = cfg_.steps_per_tick;
  const std::int64_t due = due_step ? steps_ + std::clamp<std::int64_t>(*due_step - steps_, -10 * spt, 10 * spt)
                                    : steps_ + spt;  // unknown: one tick after its arrival
  if (phys_.latency_ticks == 0) {
    set_reference(p, v, due);
  } else {
    pending_.push_back({p, v, due, steps_ + phys_.latency_ticks * spt});
  }
}

void MujocoPlant::command(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) {
  if (mode_ == Mode::Servo) receive(p, v, due_step);
}

void MujocoPlant::teach(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) {
  if (mode_ == Mode::Passive) receive(p, v, due_step);
}

Eigen::MatrixXd MujocoPlant::mass_matrix() {
  const mjModel* m = m_.get();
  mj_forward(m, d_.get());  // M(q) of the present state (the state itself is unchanged)
  std::vector<mjtNum> full(static_cast<std::size_t>(m->nv) * static_cast<std::size_t>(m->nv));
  mj_fullM(m, d_.get(), full.data());
  const int n = kin_.joints();
  Eigen::MatrixXd mj(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      mj(i, j) = full[static_cast<std::size_t>(dadr_[static_cast<std::size_t>(i)] * m->nv + dadr_[static_cast<std::size_t>(j)])];
  return mj;
}

void MujocoPlant::push(const Eigen::VectorXd& offset, double duration_s) {
  if (offset.size() != kin_.joints() || !offset.allFinite()) throw std::invalid_argument("push: bad offset");
  const int n = static_cast<int>(std::lround(duration_s / cfg_.servo.dt));
  const Eigen::MatrixXd mm = mass_matrix();
  if (n <= 0) {  // an impulse over one step: free joints would move by the offset per controller tick
    const double tick_s = cfg_.steps_per_tick * cfg_.servo.dt;
    pushes_.push_back({mm * offset / (tick_s * cfg_.servo.dt), 1});
  } else {  // a constant force for the duration: free joints would move by the offset in it
    const double d = n * cfg_.servo.dt;
    pushes_.push_back({mm * offset * (2.0 / (d * d)), n});
  }
}

void MujocoPlant::hold(const std::vector<bool>& mask, double duration_s) {
  const std::int64_t n = duration_s > 0.0 ? std::llround(duration_s / cfg_.servo.dt) : 0;
  for (std::size_t i = 0; i < hold_until_.size() && i < mask.size(); ++i) {
    if (!mask[i]) continue;
    hold_until_[i] = steps_ + n;
    const int e = eq_[i];
    m_->eq_data[e * mjNEQDATA] = d_->qpos[qadr_[i]];  // joint1 = data[0]: welded where it is
    d_->eq_active[e] = n > 0 ? 1 : 0;
  }
}

void MujocoPlant::gripper(bool close) {
  closed_ = close;
  if (!close && grasp_eq_ >= 0) d_->eq_active[grasp_eq_] = 0;
  if (!close) task_.held = false;
}

void MujocoPlant::step() {
  mjModel* m = m_.get();
  mjData* d = d_.get();
  const std::int64_t lat = static_cast<std::int64_t>(phys_.latency_ticks) * cfg_.steps_per_tick;
  while (!pending_.empty() && pending_.front().apply <= steps_) {
    const Pending c = pending_.front();
    pending_.pop_front();
    set_reference(c.p, c.v, c.due + lat);
  }
  for (std::size_t i = 0; i < hold_until_.size(); ++i)
    if (d->eq_active[eq_[i]] && steps_ >= hold_until_[i]) d->eq_active[eq_[i]] = 0;
  const double dt = cfg_.servo.dt;
  const int ext = cfg_.servo.extrapolate_steps;
  const bool moving = ref_left_ > -ext;
  const double t_left = static_cast<double>(std::max<std::int64_t>(ref_left_, -ext)) * dt;
  const PhysicsServo& sv = phys_.servo;
  const Eigen::VectorXd grav = sv.gravity ? Eigen::VectorXd(sv.gravity_scale * gravity_torque())
                                          : Eigen::VectorXd::Zero(kin_.joints());
  for (int i = 0; i < kin_.joints(); ++i) {
    const std::size_t k = static_cast<std::size_t>(i);
    const double vr = moving ? ref_v_[i] : 0.0;
    const double r1 = ref_p_[i] - ref_v_[i] * t_left + vr * dt;  // the reference at the end of the step
    const double ff = grav[i] + integral_[i];                     // torque feed-forward
    d->ctrl[act_[k]] = r1 + cfg_.servo.ff_gain * kv_over_kp_[k] * vr + ff / kp_[k];
    if (sv.ki > 0.0) {  // the integral of the error, with anti-windup
      const double e = r1 - d->qpos[qadr_[k]];
      const double u = kp_[k] * e + kv_[k] * (cfg_.servo.ff_gain * vr - d->qvel[dadr_[k]]) + ff;
      const bool saturated = std::abs(u) >= torque_max_[k] && (u > 0.0) == (e > 0.0);
      const bool held = d->eq_active[eq_[k]] != 0;
      if (std::abs(e) <= sv.i_zone && !saturated && !held)
        integral_[i] = std::clamp(integral_[i] + sv.ki * e * dt, -sv.i_max, sv.i_max);
    }
  }
  for (int v = 0; v < m->nv; ++v) d->qfrc_applied[v] = 0.0;
  for (Push& p : pushes_) {
    for (int i = 0; i < kin_.joints(); ++i) d->qfrc_applied[dadr_[static_cast<std::size_t>(i)]] += p.tau[i];
    --p.steps_left;
  }
  mj_step(m, d);
  pushes_.erase(std::remove_if(pushes_.begin(), pushes_.end(), [](const Push& p) { return p.steps_left <= 0; }),
                pushes_.end());
  if (moving) --ref_left_;
  ++steps_;
  read_joints();
  if (phys_.joint_noise == 0.0) sensed_ = q_;
  observe();
}

void MujocoPlant::observe() {
  const mjModel* m = m_.get();
  mjData* d = d_.get();
  // robot–bucket contacts of the step just taken (MuJoCo's contact list and forces are the step's)
  const int robot_root = m->body_rootid[elbow_body_[0]];
  bool contact = false;
  for (int c = 0; c < d->ncon; ++c) {
    const mjContact& con = d->contact[c];
    if (con.geom[0] < 0 || con.geom[1] < 0) continue;
    const int b0 = m->geom_bodyid[con.geom[0]];
    const int b1 = m->geom_bodyid[con.geom[1]];
    const bool robot_bucket = (b0 == bucket_body_ && m->body_rootid[b1] == robot_root) ||
                              (b1 == bucket_body_ && m->body_rootid[b0] == robot_root);
    const auto extra = [&](int b) { return std::find(extra_body_.begin(), extra_body_.end(), b) != extra_body_.end(); };
    const bool robot_extra = (extra(b0) && m->body_rootid[b1] == robot_root) ||
                             (extra(b1) && m->body_rootid[b0] == robot_root);
    if (!robot_bucket && !robot_extra) continue;
    extra_contact_ = extra_contact_ || robot_extra;
    contact = true;
    mjtNum f[6];
    mj_contactForce(m, d, c, f);
    task_.peak_contact_force = std::max(task_.peak_contact_force, std::abs(f[0]));
    task_.max_penetration = std::max(task_.max_penetration, -con.dist);
  }
  contact_this_tick_ = contact_this_tick_ || contact;
  mj_kinematics(m, d);  // positions after the step
  const Eigen::Vector3d bp = vec3(d->xpos + 3 * bucket_body_);
  const Eigen::Matrix3d br = mat3(d->xmat + 9 * bucket_body_);
  task_.bucket_displacement = (bp - ref_pos_).norm();
  task_.bucket_handle = bp;  // the bucket's origin is its handle point
  task_.bucket_tilt = std::acos(std::clamp(br.col(2).dot(ref_rot_.col(2)), -1.0, 1.0));
  // the limbs in the frame in which the bucket stands where it was reset: the approach is judged against
  // the bucket where it is now
  const Eigen::Matrix3d a = yaw_rotation(cfg_.scene.yaw) * br.transpose();
  const Eigen::Vector3d& h = cfg_.scene.handle;
  std::vector<LimbPose> limbs;
  limbs.reserve(site_.size());
  for (std::size_t e = 0; e < site_.size(); ++e) {
    const Eigen::Vector3d tip = vec3(d->site_xpos + 3 * site_[e]);
    const Eigen::Vector3d elbow = vec3(d->xpos + 3 * elbow_body_[e]);
    const Eigen::Matrix3d rot = mat3(d->xmat + 9 * elbow_body_[e]);
    const Eigen::Matrix3d limb_rot = a * rot;
    limbs.push_back({a * (tip - bp) + h, a * (elbow - bp) + h, limb_rot,
                     limb_rot * kin_.effector(static_cast<int>(e)).forearm});
    if (e == 0) {
      task_.hand = tip;
      task_.rotation = rot;
      task_.handle_distance = (tip - bp).norm();  // the bucket's origin is its handle point
    }
  }
  scene_->observe(limbs);
  const TaskState& s = scene_->state();
  task_.at_handle = s.at_handle;
  task_.from_above = s.from_above;
  task_.orientation_ok = s.orientation_ok;
  task_.over_rim = s.over_rim;
  task_.rim_height = s.rim_height;
  task_.rim_descent = s.rim_descent;
  task_.in_contact = contact_this_tick_;
  task_.grasp = s.at_handle && s.from_above && s.orientation_ok && !extra_contact_ &&
                task_.bucket_displacement < phys_.grasp_max_displacement &&
                task_.bucket_tilt < phys_.grasp_max_tilt_deg * kPi / 180.0;
  if (closed_ && !task_.held && grasp_eq_ >= 0 && (task_.grasp || s.at_handle)) {
    // the weld at the relative pose of now: body2 (the bucket) in the frame of body1 (the hand), anchor at
    // the bucket's origin (its handle point); the bucket does not jump
    const int b1 = m->eq_obj1id[grasp_eq_];
    const Eigen::Matrix3d r1 = mat3(d->xmat + 9 * b1);
    const Eigen::Vector3d rel = r1.transpose() * (vec3(d->xpos + 3 * bucket_body_) - vec3(d->xpos + 3 * b1));
    mjtNum q1inv[4], rq[4];
    mju_negQuat(q1inv, d->xquat + 4 * b1);
    mju_mulQuat(rq, q1inv, d->xquat + 4 * bucket_body_);
    mjtNum* e = m_->eq_data + mjNEQDATA * grasp_eq_;
    for (int k = 0; k < 3; ++k) {
      e[k] = 0.0;
      e[3 + k] = rel[k];
    }
    for (int k = 0; k < 4; ++k) e[6 + k] = rq[k];
    e[10] = 0.0;  // torquescale 0: a ball joint at the handle point, as a bucket hangs from its bail
    d->eq_active[grasp_eq_] = 1;
    task_.held = true;
  }
}

std::vector<Obstacle> MujocoPlant::obstacles() const {
  // the scene's objects as they stand in the bucket's reset frame, carried to where the bucket is now (the
  // inverse of the map observe() applies to the limbs), moving with it
  const Eigen::Vector3d bp = vec3(d_->xpos + 3 * bucket_body_);
  const Eigen::Matrix3d br = mat3(d_->xmat + 9 * bucket_body_);
  const Eigen::Matrix3d a = yaw_rotation(cfg_.scene.yaw) * br.transpose();  // world → reset frame
  const Eigen::Vector3d& h = cfg_.scene.handle;
  const Eigen::Vector3d v = vec3(d_->qvel + bucket_dadr_);            // free joint: world linear velocity
  const Eigen::Vector3d w = br * vec3(d_->qvel + bucket_dadr_ + 3);   // and body-frame angular velocity
  const auto world = [&](const Eigen::Vector3d& x) { return Eigen::Vector3d(a.transpose() * (x - h) + bp); };
  std::vector<Obstacle> out = task_.held ? std::vector<Obstacle>{} : scene_->own_obstacles();  // held: the arm's
  for (Obstacle& ob : out) {
    ob.p = world(ob.p);
    if (ob.shape == Shape::Capsule) ob.q = world(ob.q);
    if (ob.shape == Shape::Box) ob.yaw += std::atan2(a(0, 1), a(0, 0));  // the heading of a transposed
    const Eigen::Vector3d centre = ob.shape == Shape::Capsule    ? Eigen::Vector3d(0.5 * (ob.p + ob.q))
                                   : ob.shape == Shape::Cylinder ? Eigen::Vector3d(ob.p + 0.5 * ob.size.y() * Eigen::Vector3d::UnitZ())
                                                                 : ob.p;
    ob.velocity = v + w.cross(centre - bp);
  }
  out.insert(out.end(), extras_.begin(), extras_.end());
  return out;
}

void MujocoPlant::end_tick() {
  scene_->end_tick();
  task_.in_contact = contact_this_tick_;
  if (contact_this_tick_) ++task_.contact_ticks;
  contact_this_tick_ = false;
  if (phys_.joint_noise > 0.0) {
    sensed_ = q_;
    for (Eigen::Index i = 0; i < sensed_.size(); ++i) sensed_[i] += phys_.joint_noise * normal_(rng_);
  }
  ++ticks_;
}

}  // namespace hoap2
