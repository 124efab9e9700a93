// ici-sub's sample path without a bus: payloads serialized by Cyclone's serializer, decoded by its
// deserializer (drivers/dds/cdr_sample.h), handed to SubSampleHandler (tools/sub/sample_handler.h).
// The fuzz target tests/fuzz/fuzz_sub.cpp runs the same path on arbitrary bytes; its findings are
// pinned here.

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "core/io/result_io.h"
#include "drivers/dds/sample_check.h"
#include "tests/fuzz/sub_samples.h"
#include "tests/unit/temp_dir.h"
#include "tools/sub/sample_handler.h"

namespace {

using namespace ici::subfuzz;

// Decoded storage released at scope exit.
template <class T> struct Decoded {
  const ici::dds::CdrType &type;
  T sample{};
  explicit Decoded(const ici::dds::CdrType &t) : type(t) {}
  ~Decoded() { type.release(&sample); }
  std::string decode(const std::vector<uint8_t> &b) { return type.decode(b.data(), b.size(), &sample); }
};

TEST(CdrSample, TileRoundTripsThroughCycloneSerializerAndDeserializer) {
  const Types t;
  TileSample ts = makeTile("cam1", "S1", 1, 2, 4, 12, 6, 2, true, true);
  const std::vector<uint8_t> b = t.tile.encode(&ts.s);
  ASSERT_GE(b.size(), 4u);
  EXPECT_EQ(b[0], 0x00);
  EXPECT_EQ(b[1], 0x09) << "an @appendable type travels as D_CDR2_LE";
  EXPECT_EQ(b.size() % 4, 0u);
  Decoded<icid_v1_Tile> d(t.tile);
  ASSERT_EQ(d.decode(b), "");
  EXPECT_STREQ(d.sample.source, "cam1");
  EXPECT_STREQ(d.sample.scan_id, "S1");
  EXPECT_EQ(d.sample.tile_row, 1);
  EXPECT_EQ(d.sample.tile_col, 2);
  EXPECT_EQ(d.sample.grid.width, 4u);
  EXPECT_EQ(d.sample.grid.height, 2u);
  ASSERT_EQ(d.sample.height._length, 8u);
  EXPECT_TRUE(std::isnan(d.sample.height._buffer[0]));
  EXPECT_FLOAT_EQ(d.sample.height._buffer[7], 0.07f);
  EXPECT_EQ(d.sample.normals._length, 24u);
  ASSERT_EQ(d.sample.lights._length, 2u);
  EXPECT_STREQ(d.sample.lights._buffer[1].name, "L1");
  EXPECT_EQ(d.sample.last_frame.index, 20);
  EXPECT_EQ(ici::dds::checkTile(d.sample), "");
}

TEST(CdrSample, MalformedPayloadsAreRefusedWithTheReason) {
  const Types t;
  TileSample ts = makeTile("cam1", "S1", 0, 0, 4, 4, 4, 0, false, false);
  std::vector<uint8_t> b = t.tile.encode(&ts.s);
  Decoded<icid_v1_Tile> d(t.tile);
  EXPECT_NE(d.decode({0, 9}).find("4-byte encapsulation header"), std::string::npos);
  std::vector<uint8_t> wrongId = b;
  wrongId[1] = 0x07; // plain CDR2 for an appendable type
  EXPECT_NE(d.decode(wrongId).find("does not match the type's extensibility"), std::string::npos);
  wrongId[1] = 0x42;
  EXPECT_NE(d.decode(wrongId).find("identifier 0x0042"), std::string::npos);
  // Cut anywhere inside the data: normalize refuses, nothing is read.
  for (size_t cut : {b.size() - 1, b.size() / 2, size_t{12}}) {
    std::vector<uint8_t> shortB(b.begin(), b.begin() + static_cast<std::ptrdiff_t>(cut));
    shortB[3] = 0;
    EXPECT_NE(d.decode(shortB).find("rejected by dds_stream_normalize"), std::string::npos) << cut;
  }
  // A sequence length far beyond the bytes (height's length field, after the strings and scalars).
  std::vector<uint8_t> huge = b;
  bool patched = false;
  for (size_t i = 4; i + 4 <= huge.size(); i += 4)
    if (huge[i] == 16 && huge[i + 1] == 0 && huge[i + 2] == 0 && huge[i + 3] == 0) { // 4x4 = 16 cells
      huge[i + 3] = 0x7f;
      patched = true;
      break;
    }
  ASSERT_TRUE(patched);
  EXPECT_NE(d.decode(huge).find("rejected"), std::string::npos);
}

// The payload a writer of a shorter version of the @appendable type sends: the first `members` bytes
// of the body after the DHEADER (XCDR2 allows it; the reader defaults what is missing).
std::vector<uint8_t> shortened(const std::vector<uint8_t> &full, uint32_t members) {
  std::vector<uint8_t> b(full.begin(), full.begin() + 8 + members);
  b[3] = 0; // no padding
  for (int i = 0; i < 4; ++i) b[4 + i] = static_cast<uint8_t>(members >> (8 * i));
  return b;
}

// fuzz_sub's first finding: Cyclone DDS 0.10.2 aborts in dds_stream_read_sample when a sample of an
// @appendable type ends before a member that is itself an @appendable struct (it cannot default it).
// Such a sample is a legal XCDR2 sample from a writer with an older, shorter Tile; CdrType refuses it
// with the reason instead of passing it on to the abort.
TEST(CdrSample, ShortAppendableSampleMissingANestedStructIsRefusedNotAborted) {
  const Types t;
  TileSample ts = makeTile("cam1", "S1", 0, 0, 4, 4, 4, 0, false, false);
  const std::vector<uint8_t> full = t.tile.encode(&ts.s);
  uint32_t dheader = 0;
  std::memcpy(&dheader, full.data() + 4, 4);
  ASSERT_EQ(dheader + 8, full.size());
  // Members before grid: source (4 + 5, pad 3), scan_id (4 + 3, pad 1), part_id, tile_row (8),
  // tile_col, tile_side = 40 bytes.
  Decoded<icid_v1_Tile> d(t.tile);
  for (uint32_t members : {0u, 9u, 40u}) {
    const std::string why = d.decode(shortened(full, members));
    EXPECT_NE(why.find("a nested @appendable struct"), std::string::npos) << members << ": " << why;
  }
  // Missing only the last member (publish_time_ns, 8 bytes): a primitive, defaulted to 0.
  ts.s.publish_time_ns = 42;
  const std::vector<uint8_t> full2 = t.tile.encode(&ts.s);
  ASSERT_EQ(d.decode(shortened(full2, dheader - 8)), "");
  EXPECT_EQ(d.sample.publish_time_ns, 0);
  EXPECT_EQ(d.sample.last_frame.index, 20);
  ASSERT_EQ(d.decode(full2), "");
  EXPECT_EQ(d.sample.publish_time_ns, 42);
  // The same for a scan event cut before its grid.
  EventSample e = makeEvent(icid_v1_SCAN_ENDED, "cam1", "S1", 4, 8, 8, 0);
  Decoded<icid_v1_ScanEvent> de(t.event);
  const std::string why = de.decode(shortened(t.event.encode(&e.s), 16));
  EXPECT_NE(why.find("a nested @appendable struct"), std::string::npos) << why;
}

TEST(SubSampleHandler, AssemblesAScanFromDecodedSamplesAndRefusesBadOnes) {
  ici::test::TempDir tmp("icid_subsamples");
  const Types t;
  std::ostringstream out, err;
  ici::SubOptions o;
  o.out = tmp.path();
  o.graceS = 0.0;
  ici::SubSampleHandler h(o, out, err);
  const std::string id = "20260101T000000Z-0001";
  auto feedEvent = [&](const EventSample &e) {
    Decoded<icid_v1_ScanEvent> d(t.event);
    ASSERT_EQ(d.decode(t.event.encode(&e.s)), "");
    h.onScanEvent(d.sample, 0);
  };
  auto feedTile = [&](const TileSample &ts) {
    Decoded<icid_v1_Tile> d(t.tile);
    EXPECT_EQ(d.decode(t.tile.encode(&ts.s)), "");
    return h.onTile(d.sample, 1'700'000'000'000'000'000, 0);
  };
  feedEvent(makeEvent(icid_v1_SCAN_STARTED, "cam1", id, 4, 6, 5, 1));
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 2; ++c) EXPECT_TRUE(feedTile(makeTile("cam1", id, r, c, 4, 6, 5, 1, true, false)));
  // A scan id that would leave the result directory: refused and counted, never assembled.
  EXPECT_FALSE(feedTile(makeTile("cam1", "../x", 0, 0, 4, 6, 5, 1, true, false)));
  feedEvent(makeEvent(icid_v1_SCAN_ENDED, "cam1", id, 4, 6, 5, 1));
  h.poll(1);
  EXPECT_EQ(h.written(), 1);
  EXPECT_FALSE(h.incomplete()) << out.str();
  EXPECT_EQ(h.rejected(), 1u);
  EXPECT_NE(err.str().find("scan_id: '../x'"), std::string::npos) << err.str();
  EXPECT_NE(out.str().find("ok, 4/4 tiles"), std::string::npos) << out.str();
  // fuzz_sub's second finding: a publish time far from the receiver's clock overflowed the latency
  // difference in int64 (UB; in practice a wrapped, negative latency).
  TileSample late = makeTile("cam1", "20260101T000000Z-0002", 0, 0, 4, 4, 4, 0, false, false);
  late.s.publish_time_ns = INT64_MIN;
  EXPECT_TRUE(feedTile(late));
  ASSERT_FALSE(h.latencyMs().empty());
  EXPECT_GT(h.latencyMs().back(), 9e12) << "ms since INT64_MIN ns, not a wrapped difference";
  const ici::Result r = ici::readResult(tmp.path() / id);
  EXPECT_EQ(r.status, "ok");
  EXPECT_EQ(r.height.cols, 6);
  EXPECT_EQ(r.height.rows, 5);
  EXPECT_FALSE(std::filesystem::exists(tmp.path().parent_path() / "x"));
}

} // namespace
