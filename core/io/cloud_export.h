#pragma once
// A result as a point cloud (ici-export; docs/formats.md, Point clouds). One point per grid cell, in the
// object grid of DESIGN §1–3: cell (col j, row i) is at x = X0 + j·q, y = Y0 + i·q (mm, X along the
// image columns, Y along the transport), z = the cell's height (mm, + toward the camera, 0 = reference
// plane). A cell is known when its height is finite and its confidence > 0; it is exported when it is
// known and its confidence >= minConfidence.
//   PLY: binary little-endian, one vertex per exported cell, rows in increasing Y, columns within a row.
//   PCD: organized (WIDTH = grid width, HEIGHT = grid height, every cell in row order), binary; every
//        field of a cell that is not exported is NaN.
//   CSV: a header line, then one line per exported cell, in the PLY's order.
// Fields: x y z confidence, then intensity (the texture, 0..255) when the result has a texture, then
// nx ny nz (unit normal, object axes) when it has normals: absent rasters are omitted fields, never zeros.
// x, y, z are float32 in PLY and PCD; CSV writes x and y as doubles, the others as their float32 values,
// each in the shortest text that reads back exactly. Stateless and reentrant.

#include <cstddef>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <string>
#include <string_view>

#include "core/result.h"

namespace ici {

enum class CloudFormat { kPly, kPcd, kCsv };

struct CloudOptions {
  double minConfidence = 0.0; // in [0, 1]: cells below are not exported (NaN in an organized PCD)
};

// The format of a file name's extension (.ply, .pcd, .csv; case-insensitive), or nothing.
std::optional<CloudFormat> cloudFormatOf(const std::filesystem::path &file);
std::string_view cloudFormatName(CloudFormat format); // "ply", "pcd", "csv"

// The number of cells that would be exported (the PLY's vertex count, the CSV's data lines).
size_t countCloudPoints(const Result &result, const CloudOptions &options = {});

// Writes `result` to `out` in `format`; returns the number of points exported. Throws std::invalid_argument
// when the result is not ok (status failed: the message says so and gives its failure), when its height or
// confidence is missing or not over its grid, or when minConfidence is outside [0, 1]; std::runtime_error
// when the stream fails.
size_t writeCloud(std::ostream &out, CloudFormat format, const Result &result, const CloudOptions &options = {});
size_t writePly(std::ostream &out, const Result &result, const CloudOptions &options = {});
size_t writePcd(std::ostream &out, const Result &result, const CloudOptions &options = {});
size_t writeCsv(std::ostream &out, const Result &result, const CloudOptions &options = {});

// Writes `result` to `file` in the format of its extension, under a temporary name in the same directory
// renamed when complete (fsync first), so a failure leaves no file behind. Throws as writeCloud, and
// std::invalid_argument for an unknown extension.
size_t exportCloud(const std::filesystem::path &file, const Result &result, const CloudOptions &options = {});

} // namespace ici
