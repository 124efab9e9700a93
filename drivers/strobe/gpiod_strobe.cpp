#include "drivers/strobe/gpiod_strobe.h"

#include <gpiod.h>

#include <cerrno>
#include <cstring>

namespace ici {

GpiodStrobe::GpiodStrobe(std::string chip, std::vector<int> lines, bool activeLow, int settleUs)
    : Strobe(static_cast<int>(lines.size()), settleUs),
      chipName_(chip), chipPath_(chip.empty() || chip[0] == '/' ? chip : "/dev/" + chip), offsets_(std::move(lines)),
      activeLow_(activeLow) {}

GpiodStrobe::~GpiodStrobe() { close(); }

void GpiodStrobe::openLines() {
  chip_ = chipName_ == chipPath_ ? gpiod_chip_open(chipPath_.c_str()) : gpiod_chip_open_by_name(chipName_.c_str());
  if (chip_ == nullptr) {
    const int err = errno;
    throw StrobeError(chipPath_ + ": " + (err == ENOENT ? std::string("no such GPIO chip") : std::strerror(err)));
  }
  const int flags = activeLow_ ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
  for (int offset : offsets_) {
    gpiod_line *line = gpiod_chip_get_line(chip_, static_cast<unsigned>(offset));
    if (line == nullptr || gpiod_line_request_output_flags(line, "icid", flags, 0) != 0) {
      const int err = errno;
      closeLines();
      throw StrobeError(chipPath_ + ": line " + std::to_string(offset) + ": " +
                        (line == nullptr ? "no such line" : std::strerror(err)));
    }
    lines_.push_back(line);
  }
}

void GpiodStrobe::closeLines() {
  for (gpiod_line *line : lines_) gpiod_line_release(line);
  lines_.clear();
  if (chip_ != nullptr) gpiod_chip_close(chip_);
  chip_ = nullptr;
}

bool GpiodStrobe::setLine(int light, bool on, int64_t, const char **why) {
  if (gpiod_line_set_value(lines_[static_cast<size_t>(light)], on ? 1 : 0) == 0) return true;
  *why = "gpio strobe: line write failed";
  return false;
}

} // namespace ici
