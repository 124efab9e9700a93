#include "daemon/thread_plan.h"

#include <pthread.h>
#include <sched.h>

#include <cerrno>
#include <cstring>

#include <spdlog/spdlog.h>

namespace ici {

std::string applyThreadPlan(const std::string &name, const StageThreadConfig &plan) {
  pthread_setname_np(pthread_self(), name.substr(0, 15).c_str());
  std::string applied;
  if (plan.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(plan.cpu, &set);
    const int rc = pthread_setaffinity_np(pthread_self(), sizeof set, &set);
    if (rc != 0)
      spdlog::warn("thread {}: cannot pin to CPU {} ({}); running unpinned", name, plan.cpu, std::strerror(rc));
    else
      applied = "cpu " + std::to_string(plan.cpu);
  }
  if (plan.rtPriority > 0) {
    sched_param param{};
    param.sched_priority = plan.rtPriority;
    const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
    if (rc != 0)
      spdlog::warn("thread {}: SCHED_FIFO {} not permitted ({}); running with normal scheduling", name,
                   plan.rtPriority, std::strerror(rc));
    else
      applied += (applied.empty() ? "" : ", ") + std::string("SCHED_FIFO ") + std::to_string(plan.rtPriority);
  }
  return applied.empty() ? "not pinned" : applied;
}

} // namespace ici
