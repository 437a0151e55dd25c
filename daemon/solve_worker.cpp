#include "daemon/solve_worker.hpp"

#include <spdlog/spdlog.h>

#include <pthread.h>
#include <sched.h>

#include <cmath>
#include <cstring>
#include <limits>

namespace nmpc {

namespace {
// Left between the end of a solve and the reply deadline, for the reply itself.
constexpr double kReplyMargin_s = 0.002;
}  // namespace

SolveWorker::SolveWorker(boost::asio::io_context& io, std::unique_ptr<MpcController> mpc, Done done)
    : io_(io), mpc_(std::move(mpc)), done_(std::move(done)), thread_([this] { run(); }) {}

SolveWorker::~SolveWorker() { stop(); }

void SolveWorker::submit(const Job& job) {
  {
    std::lock_guard<std::mutex> lock(m_);
    // A waiting job is overtaken: the command it reports as sent must still
    // reach the controller's history (dead-time prediction).
    if (job_ && job_->input.has_previous && unrecorded_.size() < 64)
      unrecorded_.emplace_back(job_->input.previous_t_s, job_->input.previous);
    if (job_ && !std::isnan(job_->unsent_t_s) && unsent_.size() < 64) unsent_.push_back(job_->unsent_t_s);
    job_ = job;
  }
  cv_.notify_one();
}

void SolveWorker::set_task(std::shared_ptr<const Reference> reference) {
  {
    std::lock_guard<std::mutex> lock(m_);
    new_reference_ = std::move(reference);
    plan_ = Plan{};
  }
  cv_.notify_one();
}

void SolveWorker::set_world(WorldPtr world) {
  {
    std::lock_guard<std::mutex> lock(m_);
    new_world_ = std::move(world);
  }
  cv_.notify_one();
}

void SolveWorker::stop() {
  {
    std::lock_guard<std::mutex> lock(m_);
    if (stop_ && !thread_.joinable()) return;
    stop_ = true;
    // Under the lock: the worker replaces mpc_ (reconfigure) only while holding
    // it, so this is the controller that runs now or would run next.
    mpc_->abort();
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
}

void SolveWorker::reconfigure(const MpcSettings& settings, std::shared_ptr<const Reference> reference,
                              WorldPtr world, bool same_task, Reconfigured done) {
  {
    std::lock_guard<std::mutex> lock(m_);
    reconfigure_ = Reconfigure{settings, std::move(reference), std::move(world), same_task, std::move(done)};
  }
  cv_.notify_one();
}

std::string SolveWorker::set_realtime_priority(int priority) {
  sched_param p{};
  p.sched_priority = priority;
  const int e = pthread_setschedparam(thread_.native_handle(), SCHED_FIFO, &p);
  return e == 0 ? "" : std::strerror(e);
}

Plan SolveWorker::plan() const {
  std::lock_guard<std::mutex> lock(m_);
  return plan_;
}

bool SolveWorker::busy() const {
  std::lock_guard<std::mutex> lock(m_);
  return solving_ || job_.has_value() || undelivered_ > 0;
}

void SolveWorker::run() {
  for (;;) {
    std::unique_lock<std::mutex> lock(m_);
    cv_.wait(lock, [&] { return stop_ || job_ || new_reference_ || new_world_ || reconfigure_; });
    if (stop_) return;
    if (reconfigure_) {
      Reconfigure rc = std::move(*reconfigure_);
      reconfigure_.reset();
      lock.unlock();
      std::string error;
      std::unique_ptr<MpcController> fresh;
      try {  // built unlocked: it may take a while, and only this thread reads mpc_ unlocked
        fresh = std::make_unique<MpcController>(rc.settings, rc.reference);
        fresh->set_world(rc.world);
        fresh->inherit(*mpc_, rc.same_task);
      } catch (const std::exception& e) {  // e.g. an Ipopt option it refuses: the old controller stays
        error = e.what();
      }
      lock.lock();
      if (error.empty()) {
        if (stop_) fresh->abort();  // stop() aborted the old one meanwhile
        mpc_.swap(fresh);           // under the lock: stop() aborts mpc_ under it too; the old
                                    // controller (now in fresh) is destroyed unlocked below
        plan_ = Plan{};             // the old plan was for the old problem
      }
      lock.unlock();
      boost::asio::post(io_, [error, done = std::move(rc.done)] { done(error); });
      continue;
    }
    std::shared_ptr<const Reference> reference = std::move(new_reference_);
    new_reference_.reset();
    WorldPtr world = std::move(new_world_);
    new_world_.reset();
    std::optional<Job> job = std::move(job_);
    job_.reset();
    std::vector<std::pair<double, Command>> unrecorded;
    unrecorded.swap(unrecorded_);
    std::vector<double> unsent;
    unsent.swap(unsent_);
    solving_ = job.has_value();
    lock.unlock();

    for (const auto& [t, u] : unrecorded) mpc_->record_sent(t, u);
    for (double t : unsent) mpc_->command_not_sent(t);
    if (job && !std::isnan(job->unsent_t_s)) mpc_->command_not_sent(job->unsent_t_s);
    if (reference) {
      try {
        mpc_->set_reference(std::move(reference));
      } catch (const std::exception& e) {  // the old task stays in place (the Service checks tasks first)
        spdlog::error("controller: cannot take the new task: {}", e.what());
      }
    }
    if (world) {
      try {
        mpc_->set_world(std::move(world));
      } catch (const std::exception& e) {  // the old problem stays in place
        spdlog::error("controller: cannot rebuild the problem for the new obstacles: {}", e.what());
      }
    }
    if (!job) continue;
    // The solve must end before the reply is due; a task's first (cold) solve
    // may run on in the background, its ticks answered by the fallback.
    double max_budget = std::numeric_limits<double>::infinity();
    if (job->deadline != Clock::time_point::max() && mpc_->task_started())
      max_budget = std::chrono::duration<double>(job->deadline - Clock::now()).count() - kReplyMargin_s;
    TickResult r;
    if (!(max_budget > 0.0)) {  // already late: not worth a solve; the I/O thread has answered it
      if (job->input.has_previous) mpc_->record_sent(job->input.previous_t_s, job->input.previous);
      lock.lock();
      solving_ = false;
      continue;
    }
    try {
      r = mpc_->tick(job->input, max_budget);
    } catch (const std::exception& e) {  // e.g. out of memory: brake, keep serving
      spdlog::error("controller: tick failed: {}", e.what());
      r = TickResult{};
      r.t_s = job->input.t_s;
      r.status = TickStatus::Braking;
      r.command = mpc_->brake();
      r.brake_reason = "controller error";
    }
    // The plan behind a solved command, for the check where it is sent.
    std::shared_ptr<const Plan> plan;
    if (r.status == TickStatus::Solved || r.status == TickStatus::Truncated)
      plan = std::make_shared<const Plan>(mpc_->plan());
    lock.lock();
    if (!new_reference_) plan_ = mpc_->plan();  // a task set meanwhile: its plan is not this one
    solving_ = false;
    ++undelivered_;
    lock.unlock();
    boost::asio::post(io_, [this, seq = job->seq, r, plan = std::move(plan)] {
      {  // state() runs on this thread too, so it cannot see the count fall before done_ ran
        std::lock_guard<std::mutex> delivered(m_);
        --undelivered_;
      }
      done_(seq, r, plan);
    });
  }
}

}  // namespace nmpc
