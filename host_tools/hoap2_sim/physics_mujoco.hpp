// The physics backend of the joint server: the MJCF of dsmod.loop.mjcf (the Hoap2's joints from the robot
// description, Webots masses and inertias, the bucket a free body with a wall and a bail handle on a table)
// stepped by MuJoCo at the internal rate (the model's timestep must equal it).
//
// Servo. Each joint's position actuator (gains and ±torque limit in the model) gets the reference line of
// servo.hpp (a command is a sample p due at a step, moving at v; the line runs at most one tick past its
// due time, then holds), r the line at the end of each step. The motor torque, from the joint's own state
// (q, q̇: the true state, not the noisy published one) at the start of each step, is
//   u = kp·(r − q) + kv·(k_ff·ṙ − q̇) + s·G(q) + I,  clamped to the ±limit by the actuator,
// written as ctrl = r + k_ff·(kv/kp)·ṙ + (s·G(q) + I)/kp. G(q) is the gravity feed-forward (PhysicsServo:
// `gravity`, scale s = `gravity_scale`): the torque that holds the robot's own bodies against gravity at q,
// i.e. for joint i, −a_i · Σ_b (c_b − o_i) × m_b·g over the bodies b the joint carries (centre of mass c_b,
// axis a_i through o_i), which is the robot's part of MuJoCo's qfrc_bias at rest; loads the model does not
// carry as robot bodies (the bucket, contact) are not in it. I is the integral action (`ki`): per step
// I += ki·(r − q)·dt, with anti-windup: not while |r − q| > `i_zone` (a motion or a disturbance, not a
// steady error), not while the torque is at its limit in the direction of the error, |I| ≤ `i_max`, and not
// on a held joint (see faults). I is zeroed by a reset. Without both (the servo before them, --servo-gravity
// off --servo-ki 0) gravity makes the joints sag by G/kp, and the controller, which closes its loop on the
// measured state, holds its goal posture short of the goal by as much as its feedback needs to command that
// sag every tick (hoap2_sim/README.md, "Physics backend"). Nothing is integrated in joint space by hand.
//
// Faults as forces. KIND_OFFSET with duration d > 0: a generalised force τ = M(q)·2Δq/d² on the joints for
// d (it would move free joints by Δq in d; M is the joint-space inertia when the push arrives); d = 0: an
// impulse over one internal step that would give free joints Δq per controller tick. The servos resist
// either. KIND_HOLD: the masked joints are welded where they are (a joint equality constraint) for the
// duration; 0 releases them. A welded joint's integral is frozen (it keeps its value): the weld stands for
// the experimenter's hand, and a servo integrating against it would wind up and throw the arm on release. Optional: Gaussian noise on the sensed positions (std `joint_noise`, seeded,
// drawn once per tick; the physics sees the true state) and a command latency (a command takes effect
// `latency_ticks` ticks after it arrived, its line shifted by as much).
//
// Reset. The robot is put at the posture at rest, the bucket (its origin is the handle point) at the
// handle pose on the table, which moves under it; the bucket then settles for `settle_s` with the robot
// pinned, and its pose there is the reference of `bucket_displacement` and `bucket_tilt`.
//
// Task status. The approach (at_handle, from_above, orientation_ok, over_rim, rim_*) is the bucket scene's,
// judged against the bucket where it is now (the limbs are expressed in the bucket's reset frame); hand and
// handle_distance are the world tip and its distance to the moved handle point; handle_position stays the
// reset handle (the goal). in_contact / contact_ticks / max_penetration / peak_contact_force are MuJoCo's
// robot–bucket contacts (wall, bottom, bail; the hand passes around the bar it closes on, so a hand resting
// on its handle is no contact). grasp = at_handle ∧ from_above ∧ orientation_ok ∧ bucket moved less than
// `grasp_max_displacement` ∧ tilted less than `grasp_max_tilt_deg` (the physics judges what the contact
// flag judges kinematically) ∧ no contact of the robot with an extra object since the reset.
//
// Extra objects: the model's static bodies dsm_obstacle<k> (dsmod.loop.mjcf --obstacle), their records read
// back from its custom numbers of the same names; the robot's contacts with them count as robot contacts
// (in_contact, contact_ticks, max_penetration, peak_contact_force) and any such contact fails the grasp (a
// static object cannot be shoved aside: touching it is the failure). A --obstacle list given to the server
// must be the model's, exactly.
//
// Obstacles (obstacles()): the bucket scene's body and bar carried from the bucket's reset frame to where the
// bucket is now (the body stays a vertical cylinder: its base centre follows the bucket's bottom), each with
// the velocity of its centre (the free joint's linear velocity + ω × r), then the extra objects, at rest.
#pragma once

#include <mujoco/mujoco.h>

#include <cstdint>
#include <deque>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "plant.hpp"
#include "simulator.hpp"

namespace hoap2 {

class MujocoPlant final : public Plant {
 public:
  // Loads the model; throws std::runtime_error("PATH: problem") when it does not load, lacks a joint,
  // actuator, hold or site of the description, its timestep differs from the internal step, or its forward
  // kinematics differ from the description's (1e-9 m at the start posture).
  MujocoPlant(Kinematics kin, SimConfig cfg, PhysicsParams phys);

  const Kinematics& kinematics() const override { return kin_; }
  int steps_per_tick() const override { return cfg_.steps_per_tick; }
  void reset(const Eigen::Vector3d& handle, double yaw, const Eigen::VectorXd& posture) override;
  void set_extras(const std::vector<Obstacle>& extras) override;  // only the model's own
  void set_mode(Mode m) override;
  Mode mode() const override { return mode_; }
  void command(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) override;
  void teach(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step) override;
  void push(const Eigen::VectorXd& offset, double duration_s) override;
  void hold(const std::vector<bool>& mask, double duration_s) override;
  // Closed: at the first step with the grasp flag on (or the tip within the grasp radius), the model's weld "grasp_hold" (the grasping hand's body
  // and the bucket) is switched on at the relative position of that step, as a ball joint at the bucket's handle
  // point (torquescale 0: the bucket hangs from its bail and stays upright); open switches it off. A model without
  // the weld ignores the hand.
  void gripper(bool close) override;
  void step() override;
  void end_tick() override;
  const Eigen::VectorXd& position() const override { return sensed_; }
  const Eigen::VectorXd& velocity() const override { return qd_; }
  std::int64_t steps() const override { return steps_; }
  std::int64_t ticks() const override { return ticks_; }
  const TaskState& task() const override { return task_; }
  std::vector<Obstacle> obstacles() const override;

  // The model's end-effector positions at posture q (the --fk mode of --physics mujoco).
  Eigen::VectorXd fk(const Eigen::VectorXd& q);
  const Eigen::VectorXd& true_position() const { return q_; }
  // The servo's integral torques I [N·m] (zero without integral action) and the gravity feed-forward G(q)
  // of the present posture (unscaled, whether the servo uses it or not).
  const Eigen::VectorXd& servo_integral() const { return integral_; }
  Eigen::VectorXd gravity_torque() const;
  // G at posture q (the --gravity mode; like fk(), it moves the model's joints there, so not during a run).
  Eigen::VectorXd gravity_at(const Eigen::VectorXd& q);

 private:
  struct ModelFree {
    void operator()(mjModel* m) const { mj_deleteModel(m); }
  };
  struct DataFree {
    void operator()(mjData* d) const { mj_deleteData(d); }
  };
  struct Pending {  // a command waiting for its latency
    Eigen::VectorXd p, v;
    std::int64_t due;    // absolute internal step its p is due at, before the latency shift
    std::int64_t apply;  // internal step it takes effect
  };
  struct Push {
    Eigen::VectorXd tau;  // generalised force on the joints' dofs
    int steps_left;
  };
  void set_reference(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::int64_t due_abs);
  void receive(const Eigen::VectorXd& p, const Eigen::VectorXd& v, std::optional<std::int64_t> due_step);
  void hold_here();
  void read_joints();
  void observe();
  void pin_robot(const Eigen::VectorXd& q);
  Eigen::MatrixXd mass_matrix();

  Kinematics kin_;
  SimConfig cfg_;
  PhysicsParams phys_;
  std::unique_ptr<mjModel, ModelFree> m_;
  std::unique_ptr<mjData, DataFree> d_;
  std::vector<int> qadr_, dadr_, act_, eq_, site_, elbow_body_, jnt_;
  std::vector<double> kv_over_kp_, kp_, kv_, torque_max_;
  std::vector<std::vector<int>> carried_;  // per joint: the bodies it carries (its body and every descendant)
  Eigen::VectorXd integral_;               // the servo's integral torques
  int bucket_body_ = -1, bucket_qadr_ = -1, bucket_dadr_ = -1, table_mocap_ = -1;
  int grasp_eq_ = -1;    // the weld "grasp_hold" (-1: the model has none)
  bool closed_ = false;  // the hand is closed (gripper); it holds the bucket once the weld is on
  double table_drop_ = 0.0;  // handle height − table top
  std::unique_ptr<Scene> scene_;  // the bucket scene, judged in the bucket's reset frame
  TaskState task_;
  Mode mode_ = Mode::Servo;
  Eigen::VectorXd q_, qd_, sensed_;
  Eigen::VectorXd ref_p_, ref_v_;
  std::int64_t ref_left_ = 0;  // steps from the next step's start to the reference's due time
  std::deque<Pending> pending_;
  std::vector<Push> pushes_;
  std::vector<std::int64_t> hold_until_;
  Eigen::Vector3d ref_pos_ = Eigen::Vector3d::Zero();  // bucket origin after the settle
  Eigen::Matrix3d ref_rot_ = Eigen::Matrix3d::Identity();
  bool contact_this_tick_ = false;
  std::vector<Obstacle> extras_;  // the model's extra objects (static bodies)
  std::vector<int> extra_body_;   // their bodies
  bool extra_contact_ = false;    // the robot touched one since the reset
  std::int64_t steps_ = 0;
  std::int64_t ticks_ = 0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

}  // namespace hoap2
