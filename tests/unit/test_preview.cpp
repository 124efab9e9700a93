// preview.png (core/io/preview): the documented layout, black unknown cells, the colour scale, decimation,
// and that every result directory and stored tile gets one.

#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/imgcodecs.hpp>

#include "core/io/preview.h"
#include "core/io/result_io.h"
#include "core/io/scan_io.h"
#include "core/io/tile_dirs.h"

#include "tests/unit/temp_dir.h"

namespace {

using namespace ici;
namespace fs = std::filesystem;

class TempDir : public ici::test::TempDir {
public:
  TempDir() : ici::test::TempDir("export_preview") {}
};

bool black(const cv::Vec3b &p) { return p[0] == 0 && p[1] == 0 && p[2] == 0; }

// A ramp over the columns, some cells unknown by height (NaN) and some by confidence (0).
Result rampResult(int w, int h) {
  Result r;
  r.grid = {-2.0, 1.0, 0.01, w, h};
  r.height = cv::Mat(h, w, CV_32FC1);
  r.confidence = cv::Mat(h, w, CV_32FC1);
  r.texture = cv::Mat(h, w, CV_8UC1);
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      r.height.at<float>(i, j) = 0.1f * static_cast<float>(j) / static_cast<float>(w - 1);
      r.confidence.at<float>(i, j) = static_cast<float>((i * w + j) % 10 + 1) / 10.0f;
      r.texture.at<uint8_t>(i, j) = static_cast<uint8_t>((i * 7 + j * 3) % 256);
    }
  r.height.at<float>(1, 2) = NAN;
  r.height.at<float>(3, 5) = INFINITY;
  r.confidence.at<float>(2, 7) = 0.0f;
  return r;
}

TEST(Preview, LayoutFollowsTheDocumentedFormula) {
  // docs/formats.md: margin 8, title 20, bottom 28, colour bar 14 + labels 64, slot >= 96, body >= 120.
  const PreviewLayout a = previewLayout({100, 50});
  EXPECT_EQ(a.step, 1);
  EXPECT_EQ(a.heightPanel, cv::Rect(8, 20, 100, 50));
  EXPECT_EQ(a.colourBar, cv::Rect(116, 20, 14, 120));
  EXPECT_EQ(a.confidencePanel, cv::Rect(202, 20, 100, 50));
  EXPECT_EQ(a.texturePanel, cv::Rect(310, 20, 100, 50));
  EXPECT_EQ(a.canvas, cv::Size(418, 168));

  const PreviewLayout b = previewLayout({3000, 500}); // decimated: step ceil(3000 / 1024) = 3
  EXPECT_EQ(b.step, 3);
  EXPECT_EQ(b.heightPanel.size(), cv::Size(1000, 167));
  EXPECT_EQ(b.canvas, cv::Size(8 + 1000 + 8 + 14 + 64 + 8 + 1000 + 8 + 1000 + 8, 20 + 167 + 28));

  const PreviewLayout c = previewLayout({40, 30}); // narrow: slots keep their minimum width
  EXPECT_EQ(c.heightPanel.size(), cv::Size(40, 30));
  EXPECT_EQ(c.colourBar.x, 8 + 96 + 8);
  EXPECT_EQ(c.canvas.width, 8 + 96 + 8 + 14 + 64 + 8 + 96 + 8 + 96 + 8);

  EXPECT_THROW(previewLayout({0, 5}), std::invalid_argument);
  PreviewOptions bad;
  bad.maxPanelSide = 0;
  EXPECT_THROW(previewLayout({5, 5}, bad), std::invalid_argument);
}

TEST(Preview, UnknownCellsAreBlackAndKnownCellsNever) {
  const Result r = rampResult(60, 20);
  const cv::Mat p = renderPreview(r);
  const PreviewLayout L = previewLayout({60, 20});
  ASSERT_EQ(p.type(), CV_8UC3);
  ASSERT_EQ(p.size(), L.canvas);
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 60; ++j) {
      const bool unknown = (i == 1 && j == 2) || (i == 3 && j == 5) || (i == 2 && j == 7);
      const cv::Vec3b hp = p.at<cv::Vec3b>(L.heightPanel.y + i, L.heightPanel.x + j);
      const cv::Vec3b cp = p.at<cv::Vec3b>(L.confidencePanel.y + i, L.confidencePanel.x + j);
      const cv::Vec3b tp = p.at<cv::Vec3b>(L.texturePanel.y + i, L.texturePanel.x + j);
      EXPECT_EQ(black(hp), unknown) << i << "," << j;
      const int grey = unknown ? 0 : static_cast<int>(std::lround(r.confidence.at<float>(i, j) * 255.0f));
      EXPECT_EQ(cp, cv::Vec3b(grey, grey, grey)) << i << "," << j;
      const uint8_t t = r.texture.at<uint8_t>(i, j); // the texture is shown as it is, unknown cells too
      EXPECT_EQ(tp, cv::Vec3b(t, t, t)) << i << "," << j;
    }
}

TEST(Preview, ColoursFollowTheColourBar) {
  Result r = rampResult(64, 8);
  PreviewOptions o;
  o.heightMinMm = 0.02;
  o.heightMaxMm = 0.08;
  const cv::Mat p = renderPreview(r, o);
  const PreviewLayout L = previewLayout({64, 8}, o);
  const cv::Vec3b top = p.at<cv::Vec3b>(L.colourBar.y, L.colourBar.x);
  const cv::Vec3b bottom = p.at<cv::Vec3b>(L.colourBar.y + L.colourBar.height - 1, L.colourBar.x);
  EXPECT_NE(top, bottom);
  // Column 0 (0 mm) and column 63 (0.1 mm) lie outside the range: clamped to its ends.
  EXPECT_EQ(p.at<cv::Vec3b>(L.heightPanel.y, L.heightPanel.x), bottom);
  EXPECT_EQ(p.at<cv::Vec3b>(L.heightPanel.y, L.heightPanel.x + 63), top);
  // A flat map at the range's middle is one colour, the bar's middle's.
  r.height.setTo(0.05f);
  const cv::Mat flat = renderPreview(r, o);
  const cv::Vec3b mid = flat.at<cv::Vec3b>(L.colourBar.y + (L.colourBar.height - 1) / 2, L.colourBar.x);
  const cv::Vec3b cell = flat.at<cv::Vec3b>(L.heightPanel.y + 5, L.heightPanel.x + 30);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(cell[k], mid[k], 12) << k;
  // No height in the range is drawn black (the colour map's darkest entry is not).
  for (int j = 0; j < 64; ++j) EXPECT_FALSE(black(p.at<cv::Vec3b>(L.heightPanel.y + 4, L.heightPanel.x + j))) << j;
}

TEST(Preview, DecimatedPanelsShowEveryStepthCell) {
  // 2050 columns at 1024 a side: step 3, panel column c shows cell 3c; every other cell is unknown.
  const int w = 2050, h = 7;
  cv::Mat height(h, w, CV_32FC1, cv::Scalar(NAN));
  for (int j = 0; j < w; j += 3) height.col(j).setTo(0.01f * static_cast<float>(j % 5));
  const cv::Mat p = renderPreview(height, cv::Mat(), cv::Mat(), 0.02);
  const PreviewLayout L = previewLayout({w, h});
  ASSERT_EQ(L.step, 3);
  ASSERT_EQ(L.heightPanel.width, 684);
  ASSERT_EQ(L.heightPanel.height, 3);
  for (int r = 0; r < L.heightPanel.height; ++r)
    for (int c = 0; c < L.heightPanel.width; ++c)
      ASSERT_FALSE(black(p.at<cv::Vec3b>(L.heightPanel.y + r, L.heightPanel.x + c))) << r << "," << c;
  // No confidence and no texture: their panels are grey, not black.
  EXPECT_EQ(p.at<cv::Vec3b>(L.confidencePanel.y, L.confidencePanel.x), cv::Vec3b(96, 96, 96));
  EXPECT_EQ(p.at<cv::Vec3b>(L.texturePanel.y, L.texturePanel.x), cv::Vec3b(96, 96, 96));
}

TEST(Preview, RejectsRastersThatDoNotMatch) {
  const Result r = rampResult(10, 6);
  EXPECT_THROW(renderPreview(r.height, r.confidence(cv::Rect(0, 0, 9, 6)).clone(), r.texture, 0.01),
               std::invalid_argument);
  EXPECT_THROW(renderPreview(r.height, r.confidence, cv::Mat(6, 10, CV_32FC1), 0.01), std::invalid_argument);
  EXPECT_THROW(renderPreview(r.height, r.confidence, r.texture, 0.0), std::invalid_argument);
  EXPECT_THROW(renderPreview(cv::Mat(), r.confidence, r.texture, 0.01), std::invalid_argument);
  EXPECT_THROW(encodePng(cv::Mat(4, 4, CV_32FC1)), std::invalid_argument);
}

TEST(Preview, EncodedPngDecodesToTheRenderedImage) {
  const cv::Mat p = renderPreview(rampResult(30, 12));
  const std::vector<uint8_t> png = encodePng(p);
  const cv::Mat back = cv::imdecode(png, cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.type(), CV_8UC3);
  EXPECT_EQ(cv::norm(back, p, cv::NORM_INF), 0.0);
  cv::Mat grey(37, 53, CV_8UC1); // odd sizes, every byte value, and the other colour type
  cv::randu(grey, 0, 256);
  for (int level : {0, 1, 9}) {
    const cv::Mat g = cv::imdecode(encodePng(grey, level), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(g.type(), CV_8UC1) << level;
    EXPECT_EQ(cv::norm(g, grey, cv::NORM_INF), 0.0) << level;
  }
}

TEST(Preview, EveryResultDirectoryGetsOneAndAFailedOneWithoutHeightNone) {
  TempDir tmp;
  const Result r = rampResult(40, 25);
  writeResult(tmp.path(), r);
  const cv::Mat written = readImage(tmp.path() / "preview.png");
  EXPECT_EQ(cv::norm(written, renderPreview(r), cv::NORM_INF), 0.0);
  Result failed;
  failed.grid = {0.0, 0.0, 1.0, 0, 0};
  failed.status = "failed";
  failed.failure = "camera vanished";
  writeResult(tmp.path(), failed); // over the same directory: the stale preview goes with the rasters
  EXPECT_FALSE(fs::exists(tmp.path() / "preview.png"));
  EXPECT_TRUE(fs::exists(tmp.path() / "result.yaml"));
}

TEST(Preview, StoredTilesGetOneAtTheTileSide) {
  TempDir tmp;
  const Result r = rampResult(300, 40); // wider than kTilePreviewSide: decimated by ceil(300 / 128) = 3
  Tile t;
  t.tileRow = 3;
  t.tileCol = 1;
  t.grid = r.grid;
  t.height = r.height;
  t.confidence = r.confidence;
  t.texture = r.texture;
  const fs::path dir = tileDirOf(tmp.path(), 3, 1);
  writeTileDir(dir, t, {});
  PreviewOptions tile;
  tile.maxPanelSide = kTilePreviewSide;
  const PreviewLayout L = previewLayout({300, 40}, tile);
  EXPECT_EQ(L.step, 3);
  const cv::Mat p = readImage(dir / "preview.png");
  EXPECT_EQ(p.size(), L.canvas);
  EXPECT_EQ(cv::norm(p, renderPreview(r, tile), cv::NORM_INF), 0.0);
}

} // namespace
