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
#include "tools/sub/scan_assembler.h"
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

// fuzz_sub's out-of-memory finding (corpus/sub/regression_tile_nested_grid_cut_short): a nested
// @appendable struct whose own delimiter ends before its members passes dds_stream_normalize, but
// dds_stream_read_sample reads on from the wrong place (a float taken as a sequence length: a 4 GB
// allocation). CdrType refuses it; a struct element of a sequence cut the same way is refused too.
TEST(CdrSample, NestedStructCutShortByItsOwnDelimiterIsRefused) {
  const Types t;
  TileSample ts = makeTile("cam1", "S1", 0, 0, 4, 4, 4, 2, false, false);
  const std::vector<uint8_t> full = t.tile.encode(&ts.s);
  Decoded<icid_v1_Tile> d(t.tile);
  ASSERT_EQ(d.decode(full), "");
  // Encapsulation (4), DHEADER (4), 40 bytes of members, then grid's DHEADER: 32 bytes of members.
  auto u32 = [](const std::vector<uint8_t> &b, size_t at) {
    uint32_t v;
    std::memcpy(&v, b.data() + at, 4);
    return v;
  };
  auto put = [](std::vector<uint8_t> &b, size_t at, uint32_t v) { std::memcpy(b.data() + at, &v, 4); };
  constexpr size_t kGrid = 8 + 40;
  ASSERT_EQ(u32(full, kGrid), 32u);
  // Grid with origin_x_mm only: its DHEADER says 8, the other 24 bytes are gone.
  std::vector<uint8_t> cut(full);
  cut.erase(cut.begin() + kGrid + 4 + 8, cut.begin() + kGrid + 4 + 32);
  put(cut, kGrid, 8);
  put(cut, 4, u32(full, 4) - 24);
  const std::string why = d.decode(cut);
  EXPECT_NE(why.find("a nested @appendable struct ends before its member 1"), std::string::npos) << why;

  // The first light's planes with their name only (the element's DHEADER cut to the name).
  const std::vector<uint8_t> one = [&] {
    TileSample l = makeTile("cam1", "S1", 0, 0, 1, 1, 1, 1, false, false);
    return t.tile.encode(&l.s);
  }();
  ASSERT_EQ(d.decode(one), "");
  // One light: the sequence's DHEADER and count, then the element: DHEADER, name (4 + 3 "L0\0", pad 1),
  // height (4 + 4), confidence (4 + 4): the element is 24 bytes, the sequence 32, after first_frame.
  size_t seq = 0;
  for (size_t at = 8; at + 12 <= one.size(); at += 4)
    if (u32(one, at) == 32 && u32(one, at + 4) == 1 && u32(one, at + 8) == 24) seq = at;
  ASSERT_NE(seq, 0u) << "the lights sequence was not found";
  std::vector<uint8_t> cutLight(one);
  cutLight.erase(cutLight.begin() + seq + 12 + 8, cutLight.begin() + seq + 12 + 24);
  put(cutLight, seq + 8, 8);
  put(cutLight, seq, 32 - 16);
  put(cutLight, 4, u32(one, 4) - 16);
  // (dds_stream_normalize itself refuses this one; CdrType's walk would too.)
  EXPECT_NE(d.decode(cutLight), "");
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

// ici-sub's live path (main.cpp takes samples serialized, dds_takecdr): payloads in, decoded by the
// handler's own CdrType. The shorter Tile that makes Cyclone 0.10's dds_take abort() is refused with
// the reason and counted; the scan around it is assembled.
TEST(SubSampleHandler, PayloadsAreDecodedByTheHandlerAndUndecodableOnesCounted) {
  ici::test::TempDir tmp("icid_subpayloads");
  const Types t;
  std::ostringstream out, err;
  ici::SubOptions o;
  o.out = tmp.path();
  o.graceS = 0.0;
  ici::SubSampleHandler h(o, out, err);
  const std::string id = "S3"; // as short as the scan id the 40-byte cut below is measured for
  EventSample start = makeEvent(icid_v1_SCAN_STARTED, "cam1", id, 4, 4, 4, 0);
  const std::vector<uint8_t> sb = t.event.encode(&start.s);
  h.onScanEventPayload(sb.data(), sb.size(), 0);
  // No texture (optional): assembling such a scan used to throw in placeTile (cv::Mat::copyTo of an
  // empty texture into a fixed-size ROI), "cannot write a scan".
  TileSample ts = makeTile("cam1", id, 0, 0, 4, 4, 4, 0, false, false);
  const std::vector<uint8_t> older = shortened(t.tile.encode(&ts.s), 40), good = t.tile.encode(&ts.s);
  EXPECT_FALSE(h.onTilePayload(older.data(), older.size(), 0, 0));
  const std::vector<uint8_t> junk = {0x00, 0x09, 0x00, 0x00, 0xff, 0xff, 0xff, 0x7f};
  EXPECT_FALSE(h.onTilePayload(junk.data(), junk.size(), 0, 0));
  h.onHealthPayload(junk.data(), 3);
  EXPECT_EQ(h.undecodable(), 3u);
  EXPECT_EQ(h.rejected(), 3u);
  EXPECT_NE(err.str().find("rejected Tile sample of 48 bytes: CDR: the sample ends before member 6, a nested "
                           "@appendable struct"),
            std::string::npos)
      << err.str();
  EXPECT_NE(err.str().find("rejected Tile sample of 8 bytes: CDR: 4 bytes of XCDR2 rejected by dds_stream_normalize"),
            std::string::npos)
      << err.str();
  EXPECT_NE(err.str().find("rejected Health sample of 3 bytes: payload: 3 bytes"), std::string::npos) << err.str();
  EXPECT_TRUE(h.onTilePayload(good.data(), good.size(), 0, 0));
  EventSample end = makeEvent(icid_v1_SCAN_ENDED, "cam1", id, 4, 4, 4, 0);
  const std::vector<uint8_t> eb = t.event.encode(&end.s);
  h.onScanEventPayload(eb.data(), eb.size(), 0);
  h.poll(1);
  EXPECT_EQ(h.written(), 1);
  EXPECT_FALSE(h.incomplete()) << out.str() << err.str();
  EXPECT_NE(out.str().find("ok, 1/1 tiles"), std::string::npos) << out.str();
}

// Issue 7: every size from the network is bounded before ici-sub allocates or loops on it. An end event
// of a 65536x65536 grid in tiles of 1 would have the assembler name ~4.3e9 missing tiles.
TEST(SubSampleHandler, AnEndEventWithTooManyTilesIsRefusedBeforeAnyEnumeration) {
  ici::test::TempDir tmp("icid_subhuge");
  const Types t;
  std::ostringstream out, err;
  ici::SubOptions o;
  o.out = tmp.path();
  o.graceS = 0.0;
  ici::SubSampleHandler h(o, out, err);
  const std::string id = "20260101T000000Z-0004";
  EventSample start = makeEvent(icid_v1_SCAN_STARTED, "cam1", id, 1, 65536, 65536, 0);
  EventSample end = makeEvent(icid_v1_SCAN_ENDED, "cam1", id, 1, 65536, 65536, 0);
  EXPECT_EQ(ici::dds::checkScanEvent(end.s),
            "grid: 65536x65536 cells in tiles of 1: 4294967296 tiles (expected at most 262144)");
  const std::vector<uint8_t> sb = t.event.encode(&start.s), eb = t.event.encode(&end.s);
  h.onScanEventPayload(sb.data(), sb.size(), 0);
  h.onScanEventPayload(eb.data(), eb.size(), 0);
  h.poll(1);
  h.flush();
  EXPECT_EQ(h.written(), 0) << "no end accepted: nothing to write";
  EXPECT_EQ(h.rejected(), 1u);
  EXPECT_NE(err.str().find("4294967296 tiles (expected at most 262144)"), std::string::npos) << err.str();
  // The largest accepted: 512x512 tiles of 128 on a 65536-side grid.
  EventSample edge = makeEvent(icid_v1_SCAN_ENDED, "cam1", id, 128, 65536, 65536, 0);
  EXPECT_EQ(ici::dds::checkScanEvent(edge.s), "");
  edge.s.grid.width = 65536 - 127 + 128; // one more column of tiles: refused
  EXPECT_NE(ici::dds::checkScanEvent(edge.s), "");
}

// The assembler's own bounds, whoever calls it: the end event's tile count, scans open at once.
TEST(ScanAssemblerBounds, RefusesWhatWouldGrowWithoutBound) {
  ici::ScanAssembler a("/nonexistent-never-written", 0.0, false);
  ici::ScanEventInfo e;
  e.kind = ici::ScanEventKind::Started;
  e.scanId = "S0";
  a.onStarted("cam1", e, 0);
  e.kind = ici::ScanEventKind::Ended;
  e.grid.width = e.grid.height = 65536;
  e.grid.pitchMm = 1.0;
  e.tileSide = 1;
  try {
    a.onEnded("cam1", e, 0);
    ADD_FAILURE() << "an end event of 4294967296 tiles was taken";
  } catch (const std::length_error &x) {
    EXPECT_NE(std::string(x.what()).find("4294967296 tiles (at most 262144)"), std::string::npos) << x.what();
  }
  EXPECT_TRUE(a.poll(1).empty());
  for (size_t i = 1; i < ici::ScanAssembler::kMaxOpenScans; ++i) {
    e.kind = ici::ScanEventKind::Started;
    e.scanId = "S" + std::to_string(i);
    EXPECT_NE(a.onStarted("cam1", e, 0), "");
  }
  e.scanId = "one-too-many";
  EXPECT_THROW(a.onStarted("cam1", e, 0), std::length_error);
}

} // namespace
