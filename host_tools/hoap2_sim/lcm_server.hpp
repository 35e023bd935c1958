// LCM front end of the simulator: subscriptions, validation, the two clock modes, publication.
//
// Lockstep (default): the simulator advances exactly one controller tick per accepted joint command
// (servo mode: DSM_JOINT_COMMAND; passive mode: DSM_TEACH), then publishes the new joint state and task
// status. A command whose state_utime is non-zero and differs from the utime of the last published state
// answers an old state: it is counted as stale and does not advance the clock (so a controller that
// answers a repeated state twice cannot double-step the simulation). Start guard: until the first command
// after start (or after CMD_RESET) the current state is republished every --guard-ms wall time with the
// same utime. utime = base + simulated time (base: --utime-base, default the wall clock at start).
//
// Real time (--realtime): the internal steps run at absolute deadlines (clock_nanosleep on
// CLOCK_MONOTONIC, TIMER_ABSTIME); messages are handled between steps (at most one internal step of
// latency), the latest command sets the servo reference, due one tick after the state it answers (the
// internal step of each of the last 64 published states is kept), the state is published every tick with
// the wall clock as utime. A step that starts more than one internal period late counts as an overrun and
// the schedule is re-based on the present.
//
// Every publication of a joint state (each tick, and the start guard's repeats) is preceded by the scene's
// objects (dsm.obstacles_t on the obstacles channel, same utime, unless --no-obstacles-publish): a node
// always holds the list that belongs to the state it answers.
//
// Persistent loops (dsmod.loop.workers): a dsm.sim_reset_t on kSimResetChannel resets the server in place
// between two runs (servo mode, scene pose, start posture, extra objects, the publication of the scene's
// objects: what a server started with those options and reset by CMD_RESET would be), answered by a
// dsm.reset_ack_t on kResetAckChannel with its run id; the reset state is published right after the answer.
#pragma once

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <deque>
#include <utility>
#include <string>

#include "dsm/joint_command_t.hpp"
#include "dsm/perturbation_t.hpp"
#include "dsm/sim_control_t.hpp"
#include "dsm/sim_reset_t.hpp"
#include "options.hpp"
#include "plant.hpp"

namespace hoap2 {

inline constexpr const char* kSimResetChannel = "DSM_SIM_RESET";  // dsm.sim_reset_t in
inline constexpr const char* kResetAckChannel = "DSM_LOOP_ACK";   // dsm.reset_ack_t out

struct ServerStats {
  std::int64_t ticks = 0;           // controller ticks simulated
  std::int64_t commands = 0;        // accepted joint / teach commands
  std::int64_t rejected = 0;        // messages failing validation (count, finite, kind, mode)
  std::int64_t stale = 0;           // lockstep: commands answering an old state
  std::int64_t ignored = 0;         // commands on the channel of the other mode
  std::int64_t overruns = 0;        // real time: late internal steps
};

class LcmServer {
 public:
  LcmServer(Plant& sim, const Options& opt);
  LcmServer(const LcmServer&) = delete;
  LcmServer& operator=(const LcmServer&) = delete;

  // Runs until CMD_QUIT, --max-ticks, or a stop request; returns the process exit status.
  int run();
  const ServerStats& stats() const { return stats_; }

  // Async-signal-safe: makes run() return soon.
  static void request_stop();

 private:
  void on_command(const dsm::joint_command_t& msg, bool teach);
  void on_control(const dsm::sim_control_t& msg);
  void on_perturbation(const dsm::perturbation_t& msg);
  void on_reset(const dsm::sim_reset_t& msg);
  void advance_and_publish();
  void publish();
  void publish_obstacles(std::int64_t utime);
  std::int64_t utime_now() const;
  bool done() const;
  int run_lockstep();
  int run_realtime();

  Plant& sim_;
  Options opt_;
  lcm::LCM lcm_;
  ServerStats stats_;
  std::int64_t utime_base_ = 0;
  std::int64_t last_utime_ = 0;
  std::deque<std::pair<std::int64_t, std::int64_t>> published_;  // (utime, internal step) of recent states
  bool guard_ = true;
  bool rearm_ = false;  // a reset re-armed the start guard: publish at once
  bool quit_ = false;
};

}  // namespace hoap2
