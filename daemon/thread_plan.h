#pragma once
// Thread placement: pins the calling thread to a CPU and optionally gives it SCHED_FIFO priority.
// Not permitted (no CAP_SYS_NICE, CPU outside the affinity mask) → a warning and the thread runs on.

#include <string>

#include "daemon/daemon_config.h"

namespace ici {

// Applies the placement to the calling thread and names it (visible in top -H and the journal).
// Returns a description of what was applied ("cpu 1, SCHED_FIFO 40" / "not pinned").
std::string applyThreadPlan(const std::string &name, const StageThreadConfig &plan);

} // namespace ici
