#include "core/io/preview.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>
#include <zlib.h>

#include "core/io/scan_io.h"

namespace ici {

namespace {

// Canvas geometry, pixels (docs/formats.md, preview.png, gives the same numbers).
constexpr int kMargin = 8;     // around and between the panels
constexpr int kTitleH = 20;    // title band above the panels
constexpr int kBottomH = 28;   // band below them: the length scale bar
constexpr int kBarW = 14;      // colour bar
constexpr int kLabelW = 64;    // its labels, right of it
constexpr int kMinSlotW = 96;  // a panel's slot is at least this wide (its title fits)
constexpr int kMinBodyH = 120; // the colour bar is at least this tall (its labels fit)

const cv::Scalar kBackground(48, 48, 48); // not black: unknown cells are
const cv::Scalar kNoData(96, 96, 96);     // a panel whose raster is absent
const cv::Scalar kText(230, 230, 230);
const cv::Scalar kFailed(60, 60, 255);
constexpr double kFontScale = 0.4;

// turbo, 256 entries (BGR). Its darkest entry is far from black, so a known height is never drawn black.
const cv::Vec3b *turbo() {
  static const cv::Mat lut = [] {
    cv::Mat ramp(1, 256, CV_8UC1);
    for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(0, i) = static_cast<uint8_t>(i);
    cv::Mat colours;
    cv::applyColorMap(ramp, colours, cv::COLORMAP_TURBO);
    return colours;
  }();
  return lut.ptr<cv::Vec3b>(0);
}

void text(cv::Mat &canvas, const std::string &s, cv::Point at, const cv::Scalar &colour = kText) {
  cv::putText(canvas, s, at, cv::FONT_HERSHEY_SIMPLEX, kFontScale, colour, 1, cv::LINE_AA);
}

// Decimals that tell the colour bar's labels apart over `rangeMm`.
int decimalsFor(double rangeMm) {
  return std::clamp(2 - static_cast<int>(std::floor(std::log10(std::max(rangeMm, 1e-9)))), 0, 6);
}

// The 0.1st and 99.9th percentiles of the known heights the panel shows, from a regular subset of at
// most about 65536 of its cells (a whole result's sort cost more than drawing it).
std::pair<double, double> autoRange(const cv::Mat &height, const cv::Mat &conf, int panelStep) {
  const double cells = static_cast<double>(height.rows) * height.cols / (static_cast<double>(panelStep) * panelStep);
  const int step = panelStep * std::max(1, static_cast<int>(std::ceil(std::sqrt(cells / 65536.0))));
  std::vector<float> known;
  known.reserve(static_cast<size_t>((height.rows / step + 1) * (height.cols / step + 1)));
  for (int i = 0; i < height.rows; i += step) {
    const float *h = height.ptr<float>(i);
    const float *c = conf.empty() ? nullptr : conf.ptr<float>(i);
    for (int j = 0; j < height.cols; j += step)
      if (std::isfinite(h[j]) && (!c || c[j] > 0.0f)) known.push_back(h[j]);
  }
  if (known.empty()) return {0.0, 1.0};
  const auto at = [&](double q) {
    const auto k = static_cast<size_t>(q * static_cast<double>(known.size() - 1));
    std::nth_element(known.begin(), known.begin() + static_cast<std::ptrdiff_t>(k), known.end());
    return static_cast<double>(known[k]);
  };
  const double lo = at(0.001), hi = at(0.999);
  return {lo, hi};
}

void checkPlane(const cv::Mat &m, int type, cv::Size size, const char *what) {
  if (m.empty()) return;
  if (m.type() != type || m.size() != size)
    throw std::invalid_argument(std::string("renderPreview: ") + what + " is " + std::to_string(m.cols) + "x" +
                                std::to_string(m.rows) + " type " + std::to_string(m.type()) + " (expected " +
                                std::to_string(size.width) + "x" + std::to_string(size.height) + " type " +
                                std::to_string(type) + ", the height's)");
}

cv::Mat render(const cv::Mat &height, const cv::Mat &conf, const cv::Mat &texture, double pitchMm,
               const PreviewOptions &o, bool failed) {
  if (height.empty() || height.type() != CV_32FC1)
    throw std::invalid_argument("renderPreview: height must be a non-empty CV_32FC1 raster");
  if (!(pitchMm > 0.0) || !std::isfinite(pitchMm))
    throw std::invalid_argument("renderPreview: pitch " + std::to_string(pitchMm) + " mm (expected > 0)");
  checkPlane(conf, CV_32FC1, height.size(), "confidence");
  checkPlane(texture, CV_8UC1, height.size(), "texture");
  const PreviewLayout L = previewLayout(height.size(), o);
  const int step = L.step;
  cv::Mat canvas(L.canvas, CV_8UC3, kBackground);

  double lo = o.heightMinMm, hi = o.heightMaxMm;
  if (!std::isfinite(lo) || !std::isfinite(hi)) {
    const auto [alo, ahi] = autoRange(height, conf, step);
    if (!std::isfinite(lo)) lo = alo;
    if (!std::isfinite(hi)) hi = ahi;
  }
  if (hi < lo) std::swap(lo, hi);
  if (hi - lo < 1e-6) { // a flat map: a range of 1 µm around it, so the scale still reads
    lo -= 0.0005;
    hi += 0.0005;
  }
  const cv::Vec3b *lut = turbo();
  const double scale = 255.0 / (hi - lo);

  const cv::Rect hp = L.heightPanel, cp = L.confidencePanel, tp = L.texturePanel;
  if (conf.empty()) canvas(cp).setTo(kNoData);
  if (texture.empty()) canvas(tp).setTo(kNoData);
  for (int r = 0; r < hp.height; ++r) {
    const int i = r * step;
    const float *h = height.ptr<float>(i);
    const float *c = conf.empty() ? nullptr : conf.ptr<float>(i);
    const uint8_t *t = texture.empty() ? nullptr : texture.ptr<uint8_t>(i);
    cv::Vec3b *outH = canvas.ptr<cv::Vec3b>(hp.y + r) + hp.x;
    cv::Vec3b *outC = canvas.ptr<cv::Vec3b>(cp.y + r) + cp.x;
    cv::Vec3b *outT = canvas.ptr<cv::Vec3b>(tp.y + r) + tp.x;
    for (int col = 0; col < hp.width; ++col) {
      const int j = col * step;
      const bool known = std::isfinite(h[j]) && (!c || c[j] > 0.0f);
      if (known) {
        const double v = std::clamp((static_cast<double>(h[j]) - lo) * scale, 0.0, 255.0);
        outH[col] = lut[static_cast<int>(v + 0.5)];
      } else {
        outH[col] = cv::Vec3b(0, 0, 0);
      }
      if (c) {
        const float cc = known ? std::clamp(c[j], 0.0f, 1.0f) : 0.0f;
        const auto g = static_cast<uint8_t>(cc * 255.0f + 0.5f);
        outC[col] = cv::Vec3b(g, g, g);
      }
      if (t) outT[col] = cv::Vec3b(t[j], t[j], t[j]);
    }
  }

  // Colour bar: top = hi, bottom = lo, labelled at both ends and the middle.
  const cv::Rect cb = L.colourBar;
  for (int y = 0; y < cb.height; ++y) {
    const double f = cb.height > 1 ? 1.0 - static_cast<double>(y) / (cb.height - 1) : 1.0;
    canvas(cv::Rect(cb.x, cb.y + y, cb.width, 1)).setTo(cv::Scalar(lut[static_cast<int>(f * 255.0 + 0.5)]));
  }
  const int dec = decimalsFor(hi - lo);
  const int lx = cb.x + cb.width + 4;
  text(canvas, fmt::format("{:.{}f}", hi, dec), {lx, cb.y + 9});
  text(canvas, fmt::format("{:.{}f}", (lo + hi) / 2, dec), {lx, cb.y + cb.height / 2 + 4});
  text(canvas, fmt::format("{:.{}f}", lo, dec), {lx, cb.y + cb.height - 1});

  text(canvas, failed ? "height FAILED" : "height", {hp.x, kTitleH - 6}, failed ? kFailed : kText);
  text(canvas, "mm", {cb.x, kTitleH - 6});
  text(canvas, conf.empty() ? "confidence: none" : "confidence 0..1", {cp.x, kTitleH - 6});
  text(canvas, texture.empty() ? "texture: none" : "texture", {tp.x, kTitleH - 6});

  // Length scale bar under the height panel: 1, 2 or 5 × 10^n mm, at most 40 % of the panel's width.
  const double mmPerPx = pitchMm * step;
  const double maxMm = 0.4 * hp.width * mmPerPx;
  if (hp.width >= 10 && maxMm > 0.0) {
    const double p10 = std::pow(10.0, std::floor(std::log10(maxMm)));
    double len = p10;
    for (double m : {5.0, 2.0, 1.0})
      if (m * p10 <= maxMm) {
        len = m * p10;
        break;
      }
    const int px = std::max(1, static_cast<int>(std::lround(len / mmPerPx)));
    const int y = canvas.rows - kBottomH + 10;
    cv::line(canvas, {hp.x, y}, {hp.x + px - 1, y}, kText, 2);
    cv::line(canvas, {hp.x, y - 4}, {hp.x, y + 4}, kText, 1);
    cv::line(canvas, {hp.x + px - 1, y - 4}, {hp.x + px - 1, y + 4}, kText, 1);
    text(canvas, fmt::format("{:g} mm", len), {hp.x, y + 14});
  }
  return canvas;
}

} // namespace

PreviewLayout previewLayout(cv::Size gridSize, const PreviewOptions &o) {
  if (gridSize.width <= 0 || gridSize.height <= 0)
    throw std::invalid_argument("previewLayout: grid " + std::to_string(gridSize.width) + "x" +
                                std::to_string(gridSize.height) + " (expected both sides > 0)");
  if (o.maxPanelSide <= 0) throw std::invalid_argument("previewLayout: maxPanelSide must be > 0");
  PreviewLayout L;
  const int side = std::max(gridSize.width, gridSize.height);
  L.step = (side + o.maxPanelSide - 1) / o.maxPanelSide;
  const int pw = (gridSize.width + L.step - 1) / L.step;
  const int ph = (gridSize.height + L.step - 1) / L.step;
  const int slot = std::max(pw, kMinSlotW);
  const int bodyH = std::max(ph, kMinBodyH);
  L.heightPanel = cv::Rect(kMargin, kTitleH, pw, ph);
  L.colourBar = cv::Rect(kMargin + slot + kMargin, kTitleH, kBarW, bodyH);
  L.confidencePanel = cv::Rect(L.colourBar.x + kBarW + kLabelW + kMargin, kTitleH, pw, ph);
  L.texturePanel = cv::Rect(L.confidencePanel.x + slot + kMargin, kTitleH, pw, ph);
  L.canvas = cv::Size(L.texturePanel.x + slot + kMargin, kTitleH + bodyH + kBottomH);
  return L;
}

cv::Mat renderPreview(const cv::Mat &height, const cv::Mat &confidence, const cv::Mat &texture, double pitchMm,
                      const PreviewOptions &options) {
  return render(height, confidence, texture, pitchMm, options, false);
}

cv::Mat renderPreview(const Result &result, const PreviewOptions &options) {
  return render(result.height, result.confidence, result.texture, result.grid.pitchMm, options, result.status != "ok");
}

// PNG written here rather than by cv::imencode: libpng tries five filters on every row, which cost 2.4
// times the time of this encoder (every row filtered Up, one zlib pass) on a real preview, at about the
// same size (docs/formats.md, preview.png).
std::vector<uint8_t> encodePng(const cv::Mat &image, int level) {
  if (image.empty() || (image.type() != CV_8UC1 && image.type() != CV_8UC3))
    throw std::invalid_argument("encodePng: expected a non-empty CV_8UC1 or CV_8UC3 image");
  const int channels = image.channels();
  const size_t rowBytes = static_cast<size_t>(image.cols) * static_cast<size_t>(channels);
  // Filtered scanlines: a filter byte (2 = Up), then each byte minus the one above it (RGB order).
  std::vector<uint8_t> raw((rowBytes + 1) * static_cast<size_t>(image.rows));
  std::vector<uint8_t> prev(rowBytes, 0), cur(rowBytes);
  for (int r = 0; r < image.rows; ++r) {
    const uint8_t *src = image.ptr<uint8_t>(r);
    if (channels == 3) {
      for (size_t k = 0; k < rowBytes; k += 3) {
        cur[k] = src[k + 2];
        cur[k + 1] = src[k + 1];
        cur[k + 2] = src[k];
      }
    } else {
      std::copy(src, src + rowBytes, cur.begin());
    }
    uint8_t *dst = raw.data() + static_cast<size_t>(r) * (rowBytes + 1);
    dst[0] = 2;
    for (size_t k = 0; k < rowBytes; ++k) dst[1 + k] = static_cast<uint8_t>(cur[k] - prev[k]);
    std::swap(prev, cur);
  }
  z_stream zs{};
  if (deflateInit2(&zs, std::clamp(level, 0, 9), Z_DEFLATED, 15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
    throw std::runtime_error("encodePng: zlib deflateInit2 failed");
  std::vector<uint8_t> idat(deflateBound(&zs, static_cast<uLong>(raw.size())));
  zs.next_in = raw.data();
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = idat.data();
  zs.avail_out = static_cast<uInt>(idat.size());
  const int rc = deflate(&zs, Z_FINISH);
  idat.resize(zs.total_out);
  deflateEnd(&zs);
  if (rc != Z_STREAM_END) throw std::runtime_error("encodePng: zlib deflate failed");

  std::vector<uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  auto be32 = [&](uint32_t v) {
    for (int s = 24; s >= 0; s -= 8) png.push_back(static_cast<uint8_t>(v >> s));
  };
  auto chunk = [&](const char *type, const uint8_t *data, size_t size) {
    be32(static_cast<uint32_t>(size));
    const size_t start = png.size();
    png.insert(png.end(), type, type + 4);
    png.insert(png.end(), data, data + size);
    be32(static_cast<uint32_t>(crc32(0, png.data() + start, static_cast<uInt>(size + 4))));
  };
  uint8_t ihdr[13];
  for (int k = 0; k < 4; ++k) {
    ihdr[k] = static_cast<uint8_t>(static_cast<uint32_t>(image.cols) >> (24 - 8 * k));
    ihdr[4 + k] = static_cast<uint8_t>(static_cast<uint32_t>(image.rows) >> (24 - 8 * k));
  }
  ihdr[8] = 8;                        // bit depth
  ihdr[9] = channels == 3 ? 2 : 0;    // colour type: truecolour or greyscale
  ihdr[10] = ihdr[11] = ihdr[12] = 0; // deflate, adaptive filtering (type byte per row), no interlace
  png.reserve(png.size() + 25 + idat.size() + 12 + 12);
  chunk("IHDR", ihdr, sizeof ihdr);
  chunk("IDAT", idat.data(), idat.size());
  chunk("IEND", nullptr, 0);
  return png;
}

void writePreview(const std::filesystem::path &file, const Result &result, const PreviewOptions &options) {
  const std::vector<uint8_t> png = encodePng(renderPreview(result, options));
  // Not fsynced: it is drawn from rasters that are, and an fsync cost the output stage more than drawing it.
  writeFileAtomic(file, std::string_view(reinterpret_cast<const char *>(png.data()), png.size()), Durability::kNoSync);
}

} // namespace ici
