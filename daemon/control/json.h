#pragma once
// The little JSON the control channel needs (docs/control.md), without a new dependency:
//  - writing: string escaping and an object builder that keeps keys in insertion order;
//  - reading: the top-level members of one object (what ici-ctl needs from a reply: "ok", "error",
//    "state"). Nested values are validated and skipped, never interpreted.
// Output is always valid UTF-8: bytes that are not are written as U+FFFD, so a reply that quotes a
// client's garbage or an odd file name still parses.
// Reentrant: free functions and value types only.

#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>

namespace ici::json {

namespace detail {

// Length of the valid UTF-8 sequence starting at s[i], or 0 when s[i] does not start one.
inline size_t utf8SequenceLength(std::string_view s, size_t i) {
  const auto byte = [&](size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char b0 = byte(i);
  size_t n = 0;
  uint32_t cp = 0;
  if (b0 < 0x80) return 1;
  if (b0 >= 0xc2 && b0 <= 0xdf) {
    n = 2;
    cp = b0 & 0x1fu;
  } else if (b0 >= 0xe0 && b0 <= 0xef) {
    n = 3;
    cp = b0 & 0x0fu;
  } else if (b0 >= 0xf0 && b0 <= 0xf4) {
    n = 4;
    cp = b0 & 0x07u;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  for (size_t k = 1; k < n; ++k) {
    if ((byte(i + k) & 0xc0u) != 0x80u) return 0;
    cp = (cp << 6) | (byte(i + k) & 0x3fu);
  }
  // Overlong forms, UTF-16 surrogates and code points past U+10FFFF are not valid UTF-8.
  if ((n == 3 && cp < 0x800) || (n == 4 && cp < 0x10000) || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff))
    return 0;
  return n;
}

inline void appendUtf8(std::string &out, uint32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xc0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3f));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xe0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3f));
    out += static_cast<char>(0x80 | (cp & 0x3f));
  } else {
    out += static_cast<char>(0xf0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3f));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3f));
    out += static_cast<char>(0x80 | (cp & 0x3f));
  }
}

} // namespace detail

// Appends s as a quoted JSON string. Control characters become \n, \t, ... or \u00XX; invalid UTF-8
// becomes \ufffd, one per offending byte.
inline void appendString(std::string &out, std::string_view s) {
  static constexpr char kHex[] = "0123456789abcdef";
  out += '"';
  for (size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c >= 0x80) {
      const size_t n = detail::utf8SequenceLength(s, i);
      if (n == 0) {
        out += "\\ufffd";
        ++i;
      } else {
        out.append(s.substr(i, n));
        i += n;
      }
      continue;
    }
    switch (c) {
    case '"': out += "\\\""; break;
    case '\\': out += "\\\\"; break;
    case '\n': out += "\\n"; break;
    case '\r': out += "\\r"; break;
    case '\t': out += "\\t"; break;
    case '\b': out += "\\b"; break;
    case '\f': out += "\\f"; break;
    default:
      if (c < 0x20 || c == 0x7f) {
        out += "\\u00";
        out += kHex[c >> 4];
        out += kHex[c & 0xf];
      } else {
        out += static_cast<char>(c);
      }
    }
    ++i;
  }
  out += '"';
}

[[nodiscard]] inline std::string quote(std::string_view s) {
  std::string out;
  appendString(out, s);
  return out;
}

// Builds one JSON object on one line: ObjectBuilder().add("state", "idle").add("frames", 12).str().
// Keys are written in the order they are added; adding a key twice writes it twice (don't).
class ObjectBuilder {
public:
  ObjectBuilder &add(std::string_view key, std::string_view value) {
    appendKey(key);
    appendString(out_, value);
    return *this;
  }
  ObjectBuilder &add(std::string_view key, const char *value) { return add(key, std::string_view(value)); }
  ObjectBuilder &add(std::string_view key, const std::string &value) { return add(key, std::string_view(value)); }
  ObjectBuilder &add(std::string_view key, bool value) {
    appendKey(key);
    out_ += value ? "true" : "false";
    return *this;
  }
  template <typename T>
    requires(std::is_integral_v<T> && !std::is_same_v<T, bool>)
  ObjectBuilder &add(std::string_view key, T value) {
    appendKey(key);
    char buf[24];
    const auto r = std::to_chars(buf, buf + sizeof buf, value);
    out_.append(buf, r.ptr);
    return *this;
  }
  // NaN and infinities have no JSON spelling: they are written as null.
  ObjectBuilder &add(std::string_view key, double value) {
    appendKey(key);
    if (!std::isfinite(value)) {
      out_ += "null";
    } else {
      char buf[32];
      const auto r = std::to_chars(buf, buf + sizeof buf, value); // shortest form that reads back exactly
      out_.append(buf, r.ptr);
    }
    return *this;
  }
  ObjectBuilder &addNull(std::string_view key) {
    appendKey(key);
    out_ += "null";
    return *this;
  }
  // value must already be valid JSON (a nested object built by another ObjectBuilder, an array, ...).
  ObjectBuilder &addRaw(std::string_view key, std::string_view json) {
    appendKey(key);
    out_.append(json);
    return *this;
  }

  [[nodiscard]] std::string str() const { return out_ + '}'; }

private:
  void appendKey(std::string_view key) {
    if (out_.size() > 1) out_ += ',';
    appendString(out_, key);
    out_ += ':';
  }

  std::string out_ = "{";
};

// Reads the members of a top-level object, one at a time:
//   ObjectReader r(text); while (auto m = r.next()) { m->key; m->value (raw JSON text) }
// next() returns nothing at the end of the object; ok() is false when the text is not one complete,
// valid JSON object (the members read before the fault were still returned).
class ObjectReader {
public:
  struct Member {
    std::string key;        // unescaped
    std::string_view value; // the raw JSON text of the value, a view into the input
  };

  explicit ObjectReader(std::string_view text) : s_(text) {
    skipSpace();
    if (!consume('{')) {
      fail();
      return;
    }
    skipSpace();
    if (consume('}')) finish();
  }

  std::optional<Member> next() {
    if (done_) return std::nullopt;
    if (!first_) {
      skipSpace();
      if (!consume(',')) return fail();
    }
    first_ = false;
    skipSpace();
    Member m;
    if (!parseString(&m.key)) return fail();
    skipSpace();
    if (!consume(':')) return fail();
    skipSpace();
    const size_t start = i_;
    if (!skipValue(0)) return fail();
    m.value = s_.substr(start, i_ - start);
    skipSpace();
    if (consume('}')) finish();
    return m;
  }

  [[nodiscard]] bool ok() const { return ok_; }

  // Decodes a raw value as a string / bool; nothing when it is of another type.
  [[nodiscard]] static std::optional<std::string> asString(std::string_view raw) {
    ObjectReader r(raw, Raw{});
    std::string out;
    if (!r.parseString(&out)) return std::nullopt;
    r.skipSpace();
    if (r.i_ != raw.size()) return std::nullopt;
    return out;
  }
  [[nodiscard]] static std::optional<bool> asBool(std::string_view raw) {
    if (raw == "true") return true;
    if (raw == "false") return false;
    return std::nullopt;
  }

private:
  struct Raw {};
  ObjectReader(std::string_view text, Raw) : s_(text), done_(true) {}

  static constexpr int kMaxDepth = 64; // nesting beyond this is refused rather than recursed into

  std::nullopt_t fail() {
    ok_ = false;
    done_ = true;
    return std::nullopt;
  }
  void finish() {
    done_ = true;
    skipSpace();
    if (i_ != s_.size()) ok_ = false; // trailing garbage after the object
  }
  void skipSpace() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  bool consume(char c) {
    if (i_ < s_.size() && s_[i_] == c) {
      ++i_;
      return true;
    }
    return false;
  }
  bool consumeWord(std::string_view w) {
    if (s_.substr(i_, w.size()) != w) return false;
    i_ += w.size();
    return true;
  }
  bool parseHex4(uint32_t *v) {
    if (i_ + 4 > s_.size()) return false;
    const auto r = std::from_chars(s_.data() + i_, s_.data() + i_ + 4, *v, 16);
    if (r.ptr != s_.data() + i_ + 4) return false;
    i_ += 4;
    return true;
  }
  // out may be null (validate and skip only).
  bool parseString(std::string *out) {
    if (!consume('"')) return false;
    while (i_ < s_.size()) {
      const char c = s_[i_++];
      if (c == '"') return true;
      if (static_cast<unsigned char>(c) < 0x20) return false;
      if (c != '\\') {
        if (out) *out += c;
        continue;
      }
      if (i_ >= s_.size()) return false;
      const char e = s_[i_++];
      char plain = 0;
      switch (e) {
      case '"': plain = '"'; break;
      case '\\': plain = '\\'; break;
      case '/': plain = '/'; break;
      case 'b': plain = '\b'; break;
      case 'f': plain = '\f'; break;
      case 'n': plain = '\n'; break;
      case 'r': plain = '\r'; break;
      case 't': plain = '\t'; break;
      case 'u': {
        uint32_t cp = 0;
        if (!parseHex4(&cp)) return false;
        if (cp >= 0xd800 && cp <= 0xdbff) { // high surrogate: a low one must follow
          uint32_t lo = 0;
          if (!consumeWord("\\u") || !parseHex4(&lo) || lo < 0xdc00 || lo > 0xdfff) return false;
          cp = 0x10000 + ((cp - 0xd800) << 10) + (lo - 0xdc00);
        } else if (cp >= 0xdc00 && cp <= 0xdfff) {
          return false;
        }
        if (out) detail::appendUtf8(*out, cp);
        continue;
      }
      default: return false;
      }
      if (out) *out += plain;
    }
    return false;
  }
  bool skipNumber() {
    const size_t start = i_;
    consume('-');
    if (consume('0')) {
    } else if (i_ < s_.size() && s_[i_] >= '1' && s_[i_] <= '9') {
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
    } else {
      return false;
    }
    if (consume('.')) {
      const size_t d = i_;
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
      if (i_ == d) return false;
    }
    if (consume('e') || consume('E')) {
      if (!consume('+')) consume('-');
      const size_t d = i_;
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
      if (i_ == d) return false;
    }
    return i_ > start;
  }
  bool skipValue(int depth) {
    if (depth > kMaxDepth || i_ >= s_.size()) return false;
    const char c = s_[i_];
    if (c == '"') return parseString(nullptr);
    if (c == '{' || c == '[') {
      const char close = c == '{' ? '}' : ']';
      ++i_;
      skipSpace();
      if (consume(close)) return true;
      while (true) {
        skipSpace();
        if (c == '{') {
          if (!parseString(nullptr)) return false;
          skipSpace();
          if (!consume(':')) return false;
          skipSpace();
        }
        if (!skipValue(depth + 1)) return false;
        skipSpace();
        if (consume(close)) return true;
        if (!consume(',')) return false;
      }
    }
    if (consumeWord("true") || consumeWord("false") || consumeWord("null")) return true;
    return skipNumber();
  }

  std::string_view s_;
  size_t i_ = 0;
  bool first_ = true;
  bool done_ = false;
  bool ok_ = true;
};

// The raw value of the top-level member `key` of the object `text`; nothing when absent or when the
// text is not a valid object.
[[nodiscard]] inline std::optional<std::string_view> member(std::string_view text, std::string_view key) {
  ObjectReader r(text);
  std::optional<std::string_view> found;
  while (auto m = r.next())
    if (!found && m->key == key) found = m->value;
  if (!r.ok()) return std::nullopt;
  return found;
}

} // namespace ici::json
