// core/io/file_batch.h: files appear under their final names only at commit(), with the bytes added; a
// batch dropped before commit() leaves neither the files nor its temporaries; a failed write names the file.

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/io/file_batch.h"
#include "core/io/scan_io.h"

#include "tests/unit/temp_dir.h"

namespace {

namespace fs = std::filesystem;

std::string slurp(const fs::path &p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

size_t entries(const fs::path &dir) {
  size_t n = 0;
  for ([[maybe_unused]] const auto &e : fs::directory_iterator(dir)) ++n;
  return n;
}

TEST(FileBatch, FilesAppearOnlyAtCommitWithTheirBytes) {
  ici::test::TempDir tmp("ici_file_batch");
  const fs::path a = tmp.path() / "a.bin", b = tmp.path() / "b.tiff";
  cv::Mat raster(3, 4, CV_32FC1);
  cv::randu(raster, -1.0, 1.0);
  ici::FileBatch batch;
  batch.add(a, "first file");
  batch.addImage(b, raster);
  EXPECT_FALSE(fs::exists(a));
  EXPECT_FALSE(fs::exists(b));
  EXPECT_EQ(entries(tmp.path()), 2u) << "the two temporaries";
  batch.commit();
  EXPECT_EQ(slurp(a), "first file");
  const std::string_view expected = ici::encodeImage(b, raster);
  EXPECT_EQ(slurp(b), std::string(expected)) << "the bytes writeImageAtomic writes";
  EXPECT_EQ(entries(tmp.path()), 2u) << "no temporary left";
  const cv::Mat back = ici::readImage(b);
  EXPECT_EQ(cv::norm(back, raster, cv::NORM_INF), 0.0);
}

TEST(FileBatch, DroppedBeforeCommitLeavesNothing) {
  ici::test::TempDir tmp("ici_file_batch");
  {
    ici::FileBatch batch;
    batch.add(tmp.path() / "a.bin", "x");
    batch.add(tmp.path() / "b.bin", "y");
  }
  EXPECT_EQ(entries(tmp.path()), 0u);
}

TEST(FileBatch, MissingDirectoryNamesTheFile) {
  ici::test::TempDir tmp("ici_file_batch");
  ici::FileBatch batch;
  try {
    batch.add(tmp.path() / "no_such_dir" / "a.bin", "x");
    FAIL() << "expected an error";
  } catch (const std::runtime_error &e) {
    EXPECT_NE(std::string(e.what()).find("no_such_dir"), std::string::npos) << e.what();
  }
}

} // namespace
