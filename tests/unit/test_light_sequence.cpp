#include <gtest/gtest.h>

#include "core/light_sequence.h"
#include "core/scan.h"

using ici::FrameRecord;
using ici::LightSequence;

TEST(LightSequence, InfersRoundRobinDespiteDrops) {
  std::vector<FrameRecord> frames;
  for (int64_t i = 0; i < 40; ++i) {
    if (i % 7 == 3) continue; // dropped frames
    frames.push_back({i, i * 1000, static_cast<int>(i % 4), i * 0.1});
  }
  auto seq = LightSequence::infer(frames, 4);
  ASSERT_TRUE(seq);
  EXPECT_EQ(seq->period(), 4);
  for (int64_t i = 0; i < 40; ++i) {
    EXPECT_EQ(seq->lightOf(i), i % 4);
    EXPECT_EQ(seq->ordinalOf(i), i / 4) << i;
  }
}

TEST(LightSequence, NonUniformPattern) {
  LightSequence seq({0, 1, 0, 2});
  EXPECT_EQ(seq.perPeriod(0), 2);
  EXPECT_EQ(seq.ordinalOf(0), 0);
  EXPECT_EQ(seq.ordinalOf(2), 1);
  EXPECT_EQ(seq.ordinalOf(4), 2);
  EXPECT_EQ(seq.ordinalOf(6), 3);
  EXPECT_EQ(seq.ordinalOf(3), 0);
  EXPECT_EQ(seq.ordinalOf(7), 1);
}

TEST(LightSequence, RejectsAperiodicLights) {
  std::vector<FrameRecord> frames;
  uint32_t x = 12345; // LCG: a sequence with no period below 64
  for (int64_t i = 0; i < 400; ++i) {
    x = x * 1664525u + 1013904223u;
    frames.push_back({i, i, static_cast<int>((x >> 16) % 3), 0.0});
  }
  std::string why;
  EXPECT_FALSE(LightSequence::infer(frames, 3, &why));
  EXPECT_NE(why.find("periodic"), std::string::npos);
}
