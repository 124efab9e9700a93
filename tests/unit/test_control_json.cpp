// The control channel's JSON helper (daemon/control/json.h).

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "daemon/control/json.h"

namespace ici::json {
namespace {

TEST(ControlJson, EscapesWhatJsonRequires) {
  EXPECT_EQ(quote("plain"), R"("plain")");
  EXPECT_EQ(quote("a\"b\\c"), R"("a\"b\\c")");
  EXPECT_EQ(quote("l1\nl2\r\t\b\f"), R"("l1\nl2\r\t\b\f")");
  EXPECT_EQ(quote(std::string("\0\x01\x1f\x7f", 4)), R"("\u0000\u0001\u001f\u007f")");
  EXPECT_EQ(quote("/"), R"("/")");
}

TEST(ControlJson, KeepsValidUtf8AndReplacesInvalidBytes) {
  EXPECT_EQ(quote("Höhe µm €"), "\"Höhe µm €\"");
  EXPECT_EQ(quote("\xf0\x9f\x93\xb7"), "\"\xf0\x9f\x93\xb7\""); // 4-byte sequence
  EXPECT_EQ(quote("a\xff" "b"), R"("a\ufffdb")");
  EXPECT_EQ(quote("\xc3"), R"("\ufffd")");                 // truncated sequence
  EXPECT_EQ(quote("\xc0\xaf"), R"("\ufffd\ufffd")");       // overlong '/'
  EXPECT_EQ(quote("\xed\xa0\x80"), R"("\ufffd\ufffd\ufffd")"); // UTF-16 surrogate
}

TEST(ControlJson, BuildsObjectsInInsertionOrder) {
  const std::string s = ObjectBuilder()
                            .add("ok", true)
                            .add("state", "idle")
                            .add("part_id", uint32_t{4294967295})
                            .add("offset", int64_t{-5})
                            .add("mm", 0.125)
                            .add("nan", std::nan(""))
                            .addNull("fault")
                            .addRaw("nested", ObjectBuilder().add("a", 1).str())
                            .str();
  EXPECT_EQ(s, R"({"ok":true,"state":"idle","part_id":4294967295,"offset":-5,"mm":0.125,"nan":null,"fault":null,)"
               R"("nested":{"a":1}})");
  EXPECT_EQ(ObjectBuilder().str(), "{}");
}

TEST(ControlJson, ReadsTopLevelMembersAndSkipsNestedOnes) {
  const std::string text =
      R"( {"camera":{"state":"lost","list":[1,{"state":"x"},[]]},"state":"scan\u006eing","n":-1.5e3,)"
      R"("b":false,"z":null,"s":"\"\\\/\ud83d\udcf7\u00e9"} )";
  EXPECT_EQ(member(text, "state"), R"("scan\u006eing")");
  EXPECT_EQ(ObjectReader::asString(*member(text, "state")), "scanning");
  EXPECT_EQ(member(text, "n"), "-1.5e3");
  EXPECT_EQ(ObjectReader::asBool(*member(text, "b")), false);
  EXPECT_EQ(member(text, "z"), "null");
  EXPECT_EQ(ObjectReader::asString(*member(text, "s")), "\"\\/\xf0\x9f\x93\xb7\xc3\xa9");
  EXPECT_FALSE(member(text, "absent"));
  EXPECT_FALSE(ObjectReader::asString("12"));
  EXPECT_FALSE(ObjectReader::asBool("\"true\""));

  int count = 0;
  ObjectReader r(text);
  while (r.next()) ++count;
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(count, 6);
}

TEST(ControlJson, RefusesWhatIsNotOneValidObject) {
  for (const char *bad : {"", "[]", "{", R"({"a":})", R"({"a":1,})", R"({"a" 1})", R"({a:1})", R"({"a":1} x)",
                          R"({"a":01})", R"({"a":1.})", R"({"a":"\x"})", R"({"a":"\ud800"})", R"({"a":tru})",
                          "{\"a\":\"\n\"}", R"({"a":[1,]})"}) {
    ObjectReader r(bad);
    while (r.next()) {
    }
    EXPECT_FALSE(r.ok()) << bad;
    EXPECT_FALSE(member(bad, "a")) << bad;
  }
  std::string deep(100, '[');
  deep = R"({"a":)" + deep + std::string(100, ']') + "}";
  EXPECT_FALSE(member(deep, "a")); // nesting bound
  EXPECT_TRUE(member(R"({"a":[[[]]]})", "a"));
  EXPECT_TRUE(member("{}", "a") == std::nullopt);
}

TEST(ControlJson, BuilderOutputReadsBack) {
  const std::string weird = std::string("ctl \x01 \"q\" \\ \xff end");
  const std::string s = ObjectBuilder().add("error", weird).add("n", 3).str();
  EXPECT_EQ(ObjectReader::asString(*member(s, "error")), "ctl \x01 \"q\" \\ \xef\xbf\xbd end");
}

} // namespace
} // namespace ici::json
