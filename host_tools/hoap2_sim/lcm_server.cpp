#include "lcm_server.hpp"

#include "dsm/gripper_t.hpp"

#include <time.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include "dsm/joint_state_t.hpp"
#include "dsm/obstacles_t.hpp"
#include "dsm/reset_ack_t.hpp"
#include "dsm/task_status_t.hpp"

namespace hoap2 {
namespace {

volatile std::sig_atomic_t g_stop = 0;

std::int64_t wall_utime() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

double mono_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

template <typename T>
bool finite_prefix(const T* a, int n) {
  return std::all_of(a, a + n, [](double v) { return std::isfinite(v); });
}

}  // namespace

void LcmServer::request_stop() { g_stop = 1; }

LcmServer::LcmServer(Plant& sim, const Options& opt) : sim_(sim), opt_(opt), lcm_(opt.lcm_url) {
  if (!lcm_.good())
    throw std::runtime_error("cannot open the LCM provider '" + (opt.lcm_url.empty() ? "(default)" : opt.lcm_url) +
                             "' (udpm needs a multicast route: run inside the private network namespace)");
  utime_base_ = opt.utime_base ? *opt.utime_base : wall_utime();
  lcm::LCM::HandlerFunction<dsm::joint_command_t> cmd = [this](const lcm::ReceiveBuffer*, const std::string&,
                                                               const dsm::joint_command_t* m) { on_command(*m, false); };
  lcm::LCM::HandlerFunction<dsm::joint_command_t> teach = [this](const lcm::ReceiveBuffer*, const std::string&,
                                                                 const dsm::joint_command_t* m) { on_command(*m, true); };
  lcm::LCM::HandlerFunction<dsm::sim_control_t> ctl = [this](const lcm::ReceiveBuffer*, const std::string&,
                                                             const dsm::sim_control_t* m) { on_control(*m); };
  lcm::LCM::HandlerFunction<dsm::perturbation_t> pert = [this](const lcm::ReceiveBuffer*, const std::string&,
                                                               const dsm::perturbation_t* m) { on_perturbation(*m); };
  lcm_.subscribe(opt.channels.command, cmd);
  lcm_.subscribe(opt.channels.teach, teach);
  lcm_.subscribe(opt.channels.control, ctl);
  lcm_.subscribe(opt.channels.perturbation, pert);
  lcm::LCM::HandlerFunction<dsm::gripper_t> grip = [this](const lcm::ReceiveBuffer*, const std::string&,
                                                          const dsm::gripper_t* m) {
    sim_.gripper(m->command == dsm::gripper_t::CLOSE);
  };
  lcm_.subscribe(opt.channels.gripper, grip);
  lcm::LCM::HandlerFunction<dsm::sim_reset_t> rst = [this](const lcm::ReceiveBuffer*, const std::string&,
                                                           const dsm::sim_reset_t* m) { on_reset(*m); };
  lcm_.subscribe(kSimResetChannel, rst);
}

std::int64_t LcmServer::utime_now() const {
  if (opt_.realtime) return wall_utime();
  return utime_base_ + static_cast<std::int64_t>(std::llround(static_cast<double>(sim_.steps()) * 1e6 / opt_.internal_rate));
}

bool LcmServer::done() const {
  return quit_ || g_stop != 0 || (opt_.max_ticks > 0 && stats_.ticks >= opt_.max_ticks);
}

void LcmServer::on_command(const dsm::joint_command_t& m, bool teach) {
  const int n = sim_.joints();
  if (m.num_joints != n || !finite_prefix(m.position, n) || !finite_prefix(m.velocity, n)) {
    ++stats_.rejected;
    return;
  }
  const bool active = teach == (sim_.mode() == Mode::Passive);
  if (!active) {
    ++stats_.ignored;
    return;
  }
  if (!opt_.realtime && m.state_utime != 0 && m.state_utime != last_utime_) {
    ++stats_.stale;
    return;
  }
  ++stats_.commands;
  const Eigen::VectorXd p = Eigen::Map<const Eigen::VectorXd>(m.position, n);
  const Eigen::VectorXd v = Eigen::Map<const Eigen::VectorXd>(m.velocity, n);
  // p is due one tick after the state the command answers (lockstep: exactly one tick from now)
  std::optional<std::int64_t> due;
  if (m.state_utime != 0) {
    for (const auto& [utime, step] : published_)
      if (utime == m.state_utime) due = step + sim_.steps_per_tick();
  }
  if (teach) {
    sim_.teach(p, v, due);
  } else {
    sim_.command(p, v, due);
  }
  if (!opt_.realtime && !done()) {
    guard_ = false;
    advance_and_publish();
  }
}

void LcmServer::on_control(const dsm::sim_control_t& m) {
  const int n = sim_.joints();
  switch (m.command) {
    case dsm::sim_control_t::CMD_MODE:
      if (m.mode == dsm::joint_state_t::MODE_SERVO || m.mode == dsm::joint_state_t::MODE_PASSIVE) {
        sim_.set_mode(m.mode == dsm::joint_state_t::MODE_PASSIVE ? Mode::Passive : Mode::Servo);
        if (!opt_.realtime) guard_ = true;  // waits for the first command of the new mode
      } else {
        ++stats_.rejected;
      }
      return;
    case dsm::sim_control_t::CMD_RESET: {
      const Eigen::Vector3d h(m.bucket_position[0], m.bucket_position[1], m.bucket_position[2]);
      if (!h.allFinite() || !std::isfinite(m.bucket_yaw) || (m.num_joints != 0 && m.num_joints != n) ||
          !finite_prefix(m.posture, m.num_joints)) {
        ++stats_.rejected;
        return;
      }
      Eigen::VectorXd q = opt_.start.empty() ? sim_.kinematics().rest()
                                             : Eigen::Map<const Eigen::VectorXd>(opt_.start.data(), n).eval();
      if (m.num_joints == n) q = Eigen::Map<const Eigen::VectorXd>(m.posture, n);
      sim_.reset(h, m.bucket_yaw, q);
      if (!opt_.realtime) guard_ = true;
      return;
    }
    case dsm::sim_control_t::CMD_QUIT:
      quit_ = true;
      return;
    default:
      ++stats_.rejected;
  }
}

void LcmServer::on_reset(const dsm::sim_reset_t& m) {
  const int n = sim_.joints();
  dsm::reset_ack_t ack{};
  ack.run_id = m.run_id;
  ack.source = dsm::reset_ack_t::SOURCE_SIM;
  try {
    const Eigen::Vector3d h(m.handle[0], m.handle[1], m.handle[2]);
    if (!h.allFinite() || !std::isfinite(m.yaw)) throw std::invalid_argument("handle or yaw not finite");
    if (m.num_joints != n || !finite_prefix(m.posture, n))
      throw std::invalid_argument("posture: " + std::to_string(m.num_joints) + " angles, the robot has " +
                                  std::to_string(n) + " joints (finite)");
    if (m.publish_obstacles < dsm::sim_reset_t::PUBLISH_AUTO || m.publish_obstacles > dsm::sim_reset_t::PUBLISH_OFF)
      throw std::invalid_argument("publish_obstacles: unknown value " + std::to_string(m.publish_obstacles));
    if (m.num_extras < 0 || m.num_extras > 16) throw std::invalid_argument("num_extras: " + std::to_string(m.num_extras));
    std::vector<Obstacle> extras;
    for (int k = 0; k < m.num_extras; ++k) {  // each NUL-padded in its row (the whole row: no NUL, refused)
      const auto* row = reinterpret_cast<const char*>(m.extras[k]);
      const std::size_t len = static_cast<std::size_t>(std::find(row, row + 256, '\0') - row);
      if (len == 256) throw std::invalid_argument("extra object " + std::to_string(k) + ": not NUL-terminated");
      extras.push_back(parse_obstacle(std::string(row, len)));
    }
    sim_.set_extras(extras);  // nothing changes when it throws
    sim_.set_mode(Mode::Servo);
    sim_.reset(h, m.yaw, Eigen::Map<const Eigen::VectorXd>(m.posture, n));
    const std::vector<Obstacle> objects = sim_.obstacles();
    const bool any = std::any_of(objects.begin(), objects.end(), [](const Obstacle& o) { return o.id >= kExtraIdBase; });
    opt_.publish_obstacles = m.publish_obstacles == dsm::sim_reset_t::PUBLISH_ON ||
                             (m.publish_obstacles == dsm::sim_reset_t::PUBLISH_AUTO && any);
    if (!opt_.realtime) guard_ = rearm_ = true;
    ack.status = 0;
  } catch (const std::exception& e) {
    ++stats_.rejected;
    ack.status = 1;
    ack.error = e.what();
  }
  ack.utime = utime_now();
  lcm_.publish(kResetAckChannel, &ack);
}

void LcmServer::on_perturbation(const dsm::perturbation_t& m) {
  const int n = sim_.joints();
  if (m.num_joints != n || !std::isfinite(m.duration_s) || m.duration_s < 0.0) {
    ++stats_.rejected;
    return;
  }
  if (m.kind == dsm::perturbation_t::KIND_OFFSET && finite_prefix(m.offset, n)) {
    sim_.push(Eigen::Map<const Eigen::VectorXd>(m.offset, n), m.duration_s);
  } else if (m.kind == dsm::perturbation_t::KIND_HOLD) {
    std::vector<bool> mask(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) mask[static_cast<std::size_t>(i)] = m.hold[i] != 0;
    sim_.hold(mask, m.duration_s);
  } else {
    ++stats_.rejected;
  }
}

void LcmServer::advance_and_publish() {
  sim_.tick();
  ++stats_.ticks;
  publish();
}

void LcmServer::publish() {
  const int n = sim_.joints();
  const std::int64_t now = utime_now();
  if (opt_.publish_obstacles) publish_obstacles(now);  // first: a node has the list of the state it answers
  dsm::joint_state_t js{};
  js.utime = now;
  js.mode = sim_.mode() == Mode::Passive ? dsm::joint_state_t::MODE_PASSIVE : dsm::joint_state_t::MODE_SERVO;
  js.num_joints = static_cast<int16_t>(n);
  for (int i = 0; i < n; ++i) {
    js.position[i] = sim_.position()[i];
    js.velocity[i] = sim_.velocity()[i];
  }
  lcm_.publish(opt_.channels.state, &js);
  last_utime_ = now;
  published_.emplace_back(now, sim_.steps());
  while (published_.size() > 64) published_.pop_front();

  const TaskState& t = sim_.task();
  dsm::task_status_t ts{};
  ts.utime = now;
  ts.sim_tick = sim_.ticks();
  for (int k = 0; k < 3; ++k) {
    ts.hand_position[k] = t.hand[k];
    ts.handle_position[k] = t.handle[k];
  }
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) ts.hand_rotation[3 * r + c] = t.rotation(r, c);
  ts.handle_distance = t.handle_distance;
  ts.in_contact = t.in_contact ? 1 : 0;
  ts.contact_ticks = t.contact_ticks;
  ts.max_penetration = t.max_penetration;
  ts.at_handle = t.at_handle ? 1 : 0;
  ts.from_above = t.from_above ? 1 : 0;
  ts.orientation_ok = t.orientation_ok ? 1 : 0;
  ts.grasp = t.grasp ? 1 : 0;
  ts.held = t.held ? 1 : 0;
  for (int k = 0; k < 3; ++k) ts.bucket_handle[k] = t.bucket_handle[k];
  ts.over_rim = t.over_rim ? 1 : 0;
  ts.rim_height = t.rim_height;
  ts.rim_descent = t.rim_descent;
  ts.bucket_displacement = t.bucket_displacement;
  ts.bucket_tilt = t.bucket_tilt;
  ts.peak_contact_force = t.peak_contact_force;
  ts.num_hands = static_cast<int8_t>(t.hands);
  for (std::size_t h = 0; h < 2; ++h) {
    const bool one = t.hands <= 1;  // the bucket scene: its single hand is hand 0
    if (one && h > 0) break;
    for (std::size_t k = 0; k < 3; ++k) {
      ts.hands_position[3 * h + k] = one ? t.hand[static_cast<Eigen::Index>(k)] : t.hand_tip[h][static_cast<Eigen::Index>(k)];
      ts.hands_handle_position[3 * h + k] = one ? t.handle[static_cast<Eigen::Index>(k)] : t.hand_handle[h][static_cast<Eigen::Index>(k)];
    }
    ts.hands_handle_distance[h] = one ? t.handle_distance : t.hand_distance[h];
    ts.hands_at_handle[h] = (one ? t.at_handle : t.hand_at_handle[h]) ? 1 : 0;
    ts.hands_from_above[h] = (one ? t.from_above : t.hand_from_above[h]) ? 1 : 0;
  }
  lcm_.publish(opt_.channels.task, &ts);
}

void LcmServer::publish_obstacles(std::int64_t utime) {
  const std::vector<Obstacle> obs = sim_.obstacles();
  dsm::obstacles_t m{};
  m.utime = utime;
  const std::size_t count = std::min<std::size_t>(obs.size(), dsm::obstacles_t::MAX);
  m.count = static_cast<int32_t>(count);
  for (std::size_t k = 0; k < count; ++k) {
    const Obstacle& o = obs[k];
    m.id[k] = o.id;
    m.shape[k] = static_cast<int8_t>(o.shape);
    m.flags[k] = o.flags;
    for (Eigen::Index i = 0; i < 3; ++i) {
      const std::size_t j = static_cast<std::size_t>(i);
      m.p[k][j] = o.p[i];
      m.q[k][j] = o.q[i];
      m.size[k][j] = o.size[i];
      m.velocity[k][j] = o.velocity[i];
    }
    m.yaw[k] = o.yaw;
  }
  lcm_.publish(opt_.channels.obstacles, &m);
}

int LcmServer::run() { return opt_.realtime ? run_realtime() : run_lockstep(); }

int LcmServer::run_lockstep() {
  double next_guard = mono_seconds();
  while (!done()) {
    int timeout_ms = 100;
    if (guard_) {
      const double now = mono_seconds();
      if (now >= next_guard) {
        publish();
        next_guard = now + opt_.guard_s;
      }
      timeout_ms = std::max(1, static_cast<int>(std::ceil((next_guard - now) * 1000.0)));
    }
    const bool was_guarding = guard_;
    if (lcm_.handleTimeout(timeout_ms) < 0 && errno != EINTR && g_stop == 0) {
      std::fprintf(stderr, "hoap2_sim: error: LCM receive failed\n");
      return 1;
    }
    if ((guard_ && !was_guarding) || rearm_) next_guard = mono_seconds();  // re-armed (reset, mode): publish at once
    rearm_ = false;
  }
  return 0;
}

int LcmServer::run_realtime() {
  const long period_ns = std::lround(1e9 / opt_.internal_rate);
  timespec next{};
  clock_gettime(CLOCK_MONOTONIC, &next);
  int sub = 0;
  publish();
  while (!done()) {
    while (lcm_.handleTimeout(0) > 0 && !done()) {
    }
    if (done()) break;
    sim_.step();
    if (++sub == sim_.steps_per_tick()) {
      sub = 0;
      sim_.end_tick();
      ++stats_.ticks;
      publish();
    }
    next.tv_nsec += period_ns;
    while (next.tv_nsec >= 1000000000L) {
      next.tv_nsec -= 1000000000L;
      ++next.tv_sec;
    }
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr) == EINTR && g_stop == 0) {
    }
    timespec now{};
    clock_gettime(CLOCK_MONOTONIC, &now);
    const long long late = (static_cast<long long>(now.tv_sec) - next.tv_sec) * 1000000000LL + (now.tv_nsec - next.tv_nsec);
    if (late > period_ns) {
      ++stats_.overruns;
      next = now;
    }
  }
  return 0;
}

}  // namespace hoap2
