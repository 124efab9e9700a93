#pragma once
// What a subscriber accepts from the bus (ici-sub, tests). A sample that Cyclone could decode may still
// be nonsense from a buggy or hostile peer: sizes that disagree, tile indices out of range, a scan id
// that is not a plain name (it becomes a directory). Each check returns what is wrong, naming the
// field and the value, or an empty string. Views built from a checked sample borrow its buffers.

#include <string>
#include <string_view>
#include <vector>

#include "core/tile_finisher.h"
#include "drivers/dds/publisher.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"

namespace ici::dds {

inline constexpr uint32_t kMaxTileSide = 4096;     // cells per side of one tile
inline constexpr int64_t kMaxTileIndex = 1 << 20;  // tile rows or columns of a scan

// A scan id or light name that is safe as a file name: 1..64 of A-Z a-z 0-9 _ - . , not starting with '.'.
bool plainName(std::string_view s);

std::string checkTile(const icid_v1_Tile &s);
std::string checkScanEvent(const icid_v1_ScanEvent &s);

// The tile's planes as cv::Mat headers over the sample's buffers (checkTile first).
Tile tileView(const icid_v1_Tile &s);
std::vector<std::string> lightNames(const icid_v1_Tile &s);
ScanEventInfo scanEventOf(const icid_v1_ScanEvent &s);
Grid gridOf(const icid_v1_GridSpec &g);

} // namespace ici::dds
