#include "tests/support/gv_fake_camera.h"

#include <arv.h>

#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <stdexcept>

namespace ici::test {
namespace {

// Aravis' fill-pattern callback type, adapted to the class.
void fillPattern(ArvBuffer *buffer, void *self, guint32 /*exposureUs*/, guint32 /*gain*/, ArvPixelFormat format) {
  static_cast<GvFakeCamera *>(self)->fillFrom(buffer, static_cast<uint32_t>(format));
}

// The fake camera's built-in GenICam XML without the given PixelFormat entries, written to a file.
std::string writeXmlWithout(const std::vector<std::string> &formats) {
  ArvFakeCamera *probe = arv_fake_camera_new("probe");
  size_t size = 0;
  const char *xml = arv_fake_camera_get_genicam_xml(probe, &size);
  std::string text(xml ? xml : "", xml ? size : 0);
  g_object_unref(probe);
  for (const auto &f : formats)
    text = std::regex_replace(text, std::regex("<EnumEntry Name=\"" + f + "\"[^>]*>[\\s\\S]*?</EnumEntry>"), "");
  static int n = 0;
  const auto path = std::filesystem::temp_directory_path() /
                    ("ici_gv_fake_" + std::to_string(::getpid()) + "_" + std::to_string(n++) + ".xml");
  std::ofstream(path) << text;
  return path.string();
}

} // namespace

GvFakeCamera::GvFakeCamera(std::vector<cv::Mat> frames, const GvFakeOptions &options)
    : frames_(std::move(frames)), address_(options.address) {
  const double frameRateHz = options.frameRateHz;
  if (frames_.empty()) throw std::invalid_argument("GvFakeCamera: no frames");
  for (const cv::Mat &f : frames_)
    if (f.size() != frames_.front().size() || f.type() != frames_.front().type() ||
        (f.type() != CV_8UC1 && f.type() != CV_16UC1))
      throw std::invalid_argument("GvFakeCamera: frames must share one size and be CV_8UC1 or CV_16UC1");
  if (frameRateHz <= 0) throw std::invalid_argument("GvFakeCamera: frame rate must be positive");
  if (!options.hiddenPixelFormats.empty()) xmlFile_ = writeXmlWithout(options.hiddenPixelFormats);
  ArvGvFakeCamera *fake =
      xmlFile_.empty() ? arv_gv_fake_camera_new(address_.c_str(), options.serial.c_str())
                       : arv_gv_fake_camera_new_full(address_.c_str(), options.serial.c_str(), xmlFile_.c_str());
  if (!fake || !arv_gv_fake_camera_is_running(fake)) {
    if (fake) g_object_unref(fake);
    if (!xmlFile_.empty()) std::filesystem::remove(xmlFile_);
    throw std::runtime_error("GvFakeCamera: cannot serve GigE Vision on " + address_ +
                             ":3956 (is another fake camera running?)");
  }
  fake_ = fake;
  ArvFakeCamera *cam = arv_gv_fake_camera_get_fake_camera(fake);
  const auto w = static_cast<guint32>(width()), h = static_cast<guint32>(height());
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_SENSOR_WIDTH, w);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_SENSOR_HEIGHT, h);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_X_OFFSET, 0);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_Y_OFFSET, 0);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_WIDTH, w);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_HEIGHT, h);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_PIXEL_FORMAT,
                                 bitDepth() == 16 ? ARV_PIXEL_FORMAT_MONO_16 : ARV_PIXEL_FORMAT_MONO_8);
  arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_ACQUISITION_FRAME_PERIOD_US,
                                 static_cast<guint32>(1e6 / frameRateHz));
  arv_fake_camera_set_fill_pattern(cam, &fillPattern, this);
}

GvFakeCamera::~GvFakeCamera() {
  // Unref stops and joins the fake's thread, so no fill callback outlives this object.
  g_object_unref(static_cast<ArvGvFakeCamera *>(fake_));
  if (!xmlFile_.empty()) std::filesystem::remove(xmlFile_);
}

void GvFakeCamera::fillFrom(void *opaque, uint32_t pixelFormat) {
  auto *buffer = static_cast<ArvBuffer *>(opaque);
  const int64_t k = served_.fetch_add(1);
  if (k == 0) firstId_ = static_cast<int64_t>(arv_buffer_get_frame_id(buffer));
  const cv::Mat &f = frame(k);
  const int w = arv_buffer_get_image_width(buffer);
  const int h = arv_buffer_get_image_height(buffer);
  const int bytesPerPixel = static_cast<int>(ARV_PIXEL_FORMAT_BIT_PER_PIXEL(pixelFormat) / 8);
  // The fake's buffer holds one payload of the current region and format; its reported data size is
  // the received size, 0 on the sending side.
  auto *data = static_cast<uint8_t *>(const_cast<void *>(arv_buffer_get_data(buffer, nullptr)));
  if (!data || w <= 0 || h <= 0 || bytesPerPixel <= 0) return;
  const uint32_t wanted = bitDepth() == 16 ? ARV_PIXEL_FORMAT_MONO_16 : ARV_PIXEL_FORMAT_MONO_8;
  const size_t rowBytes = static_cast<size_t>(w) * static_cast<size_t>(bytesPerPixel);
  ArvFakeCamera *cam = arv_gv_fake_camera_get_fake_camera(static_cast<ArvGvFakeCamera *>(fake_));
  guint32 x = 0, y = 0;
  arv_fake_camera_read_register(cam, ARV_FAKE_CAMERA_REGISTER_X_OFFSET, &x);
  arv_fake_camera_read_register(cam, ARV_FAKE_CAMERA_REGISTER_Y_OFFSET, &y);
  if (pixelFormat != wanted || static_cast<int>(x) + w > f.cols || static_cast<int>(y) + h > f.rows) {
    std::memset(data, 0, rowBytes * static_cast<size_t>(h));
    mismatches_.fetch_add(1);
    return;
  }
  const cv::Mat region = f(cv::Rect(static_cast<int>(x), static_cast<int>(y), w, h));
  for (int r = 0; r < h; ++r) std::memcpy(data + static_cast<size_t>(r) * rowBytes, region.ptr(r), rowBytes);
}

int64_t GvFakeCamera::servedIndexOf(int64_t frameId) const {
  const int64_t first = firstId_.load();
  if (first < 0) return -1;
  constexpr int64_t kWrap = 65535; // 16-bit GVSP block ids skip 0
  return ((frameId - first) % kWrap + kWrap) % kWrap;
}

} // namespace ici::test
