// ici-optics: prints the optical performance of a set-up (docs/optics.md).

#include "tools/optics/optics_calc.h"

#include <cstdio>
#include <exception>
#include <string>
#include <vector>

int main(int argc, char **argv) {
  try {
    const ici::OpticsCommand cmd = ici::parseOpticsArgs(std::vector<std::string>(argv + 1, argv + argc));
    if (cmd.help) {
      std::fputs(ici::opticsUsage().c_str(), stdout);
      return 0;
    }
    std::fputs(ici::formatOptics(cmd.setup, ici::computeOptics(cmd.setup), cmd.json).c_str(), stdout);
    return 0;
  } catch (const std::exception &e) {
    std::fprintf(stderr, "%s\n%s", e.what(), ici::opticsUsage().c_str());
    return 2;
  }
}
