#include "drivers/dds/cdr_sample.h"

#include <cstring>
#include <stdexcept>

#include <fmt/format.h>

#include <dds/ddsi/ddsi_cdrstream.h>
#include <dds/ddsi/ddsi_serdata_default.h>

namespace ici::dds {

namespace {

// Encapsulation identifiers (DDS-XTypes 7.6.3.1.2), as the big-endian first two bytes of a payload.
constexpr uint16_t kCdrBe = 0x0000, kCdrLe = 0x0001, kPlCdrBe = 0x0002, kPlCdrLe = 0x0003, kCdr2Be = 0x0006,
                   kCdr2Le = 0x0007, kDCdr2Be = 0x0008, kDCdr2Le = 0x0009, kPlCdr2Be = 0x000a, kPlCdr2Le = 0x000b;
enum class Format { Plain, Delimited, ParameterList };

// The top-level type's encoding, from its first op (idlc: DLC appendable, PLC mutable, else final).
Format formatOf(const uint32_t *ops) {
  switch (ops[0] & DDS_OP_MASK) {
  case DDS_OP_DLC:
    return Format::Delimited;
  case DDS_OP_PLC:
    return Format::ParameterList;
  default:
    return Format::Plain;
  }
}


// Cyclone DDS 0.10.2 accepts an @appendable sample that ends early (a writer with an older, shorter
// version of the type: XTypes allows it) and gives the missing members their default values when it
// reads the sample; but two cases go wrong (both found by fuzz_sub, docs/fuzzing.md):
// - defaulting a missing member whose type is itself an @appendable struct (Tile.grid, Tile.first_frame,
//   ScanEvent.grid: GridSpec, FrameRef) reaches abort() in dds_stream_skip_default;
// - a nested @appendable struct (a member, or an element of a sequence) whose own delimiter ends before
//   its members do passes dds_stream_normalize, but dds_stream_read_sample then reads on from the wrong
//   place: a float of the next member taken as a sequence length made it allocate 4 GB.
// So before reading, walk the members of the normalized XCDR2 data and refuse a sample with a nested
// struct missing or cut short. Members of the types idlc emits for icid's IDL: primitives, enums,
// bounded and unbounded strings, sequences of those or of structs, nested structs.
class MemberWalk {
public:
  MemberWalk(const uint8_t *d, uint32_t size) : d_(d), size_(size) {}

  // The struct whose ops start at `ops` (its DLC), its members from pos_ up to `end`. Nested (depth > 0):
  // every member must be there. Returns "" or the reason.
  std::string walk(const uint32_t *ops, uint64_t end, int depth) {
    int member = 0;
    for (const uint32_t *op = ops + 1; (*op & DDS_OP_MASK) == DDS_OP_ADR; ++member) {
      const uint32_t insn = *op;
      const auto type = DDS_OP_TYPE(insn), sub = DDS_OP_SUBTYPE(insn);
      const bool present = pos_ < end && pos_ + 4 <= size_;
      if (!present && depth > 0)
        return fmt::format("CDR: a nested @appendable struct ends before its member {} (a shorter version of the "
                           "type; Cyclone DDS 0.10 misreads it)",
                           member);
      switch (type) {
      case DDS_OP_VAL_1BY: case DDS_OP_VAL_BLN: case DDS_OP_VAL_2BY: case DDS_OP_VAL_4BY: case DDS_OP_VAL_8BY:
        if (present) {
          const uint64_t n = prim(type);
          align(std::min<uint64_t>(n, 4));
          pos_ += n;
        }
        op += 2;
        break;
      case DDS_OP_VAL_ENU:
        if (present) {
          const uint64_t n = DDS_OP_TYPE_SZ(insn);
          align(n);
          pos_ += n;
        }
        op += 3;
        break;
      case DDS_OP_VAL_STR: case DDS_OP_VAL_BST:
        if (present) {
          align(4);
          pos_ += 4 + word();
        }
        op += type == DDS_OP_VAL_STR ? 2 : 3;
        break;
      case DDS_OP_VAL_SEQ: case DDS_OP_VAL_BSQ: {
        const uint64_t n = prim(sub);
        const int words = n ? 2 : (sub == DDS_OP_VAL_BST || sub == DDS_OP_VAL_ENU) ? 3 : 4;
        const int jsrWord = words + (type == DDS_OP_VAL_BSQ ? 1 : 0) - 1;
        if (present) {
          align(4);
          if (n) { // primitives: count, then the elements
            const uint64_t count = word();
            pos_ += 4;
            align(std::min<uint64_t>(n, 4));
            pos_ += count * n;
          } else if (sub == DDS_OP_VAL_STU || sub == DDS_OP_VAL_EXT) { // DHEADER, count, delimited elements
            const uint64_t seqEnd = pos_ + 4 + word();
            pos_ += 4;
            const uint64_t count = word();
            pos_ += 4;
            const uint32_t *elem = op + DDS_OP_ADR_JSR(op[jsrWord]);
            if ((*elem & DDS_OP_MASK) != DDS_OP_DLC) return ""; // final elements: not judged
            for (uint64_t i = 0; i < count && pos_ < seqEnd; ++i)
              if (auto bad = nested(elem, seqEnd, depth); !bad.empty()) return bad;
            pos_ = seqEnd;
          } else { // strings or enums: the DHEADER says how long
            pos_ += 4 + word();
          }
        }
        op += words + (type == DDS_OP_VAL_BSQ ? 1 : 0);
        break;
      }
      case DDS_OP_VAL_EXT: {
        const uint32_t *target = op + DDS_OP_ADR_JSR(op[2]);
        const bool delimited = (*target & DDS_OP_MASK) == DDS_OP_DLC;
        if (!present && delimited)
          return fmt::format("CDR: the sample ends before member {}, a nested @appendable struct (a shorter version "
                             "of the type; Cyclone DDS 0.10 cannot default it)",
                             member);
        if (present) {
          if (!delimited) return ""; // a final struct: stop here
          if (auto bad = nested(target, end, depth); !bad.empty()) return bad;
        }
        op += 3;
        break;
      }
      default:
        return ""; // a member kind icid's types do not use: not judged
      }
      // Absent members of the top level are defaulted safely; later ones are still looked at.
    }
    return "";
  }

private:
  // One delimited struct at pos_: its DHEADER, then its members, which must end within it.
  std::string nested(const uint32_t *ops, uint64_t outerEnd, int depth) {
    align(4);
    if (pos_ + 4 > size_) return "CDR: a nested struct's delimiter is past the end of the sample";
    const uint64_t end = pos_ + 4 + word();
    if (end > outerEnd) return "CDR: a nested struct's delimiter reaches past the struct around it";
    pos_ += 4;
    if (auto bad = walk(ops, end, depth + 1); !bad.empty()) return bad;
    pos_ = end;
    return "";
  }
  static uint64_t prim(uint32_t t) {
    switch (t) {
    case DDS_OP_VAL_1BY: case DDS_OP_VAL_BLN: return 1;
    case DDS_OP_VAL_2BY: return 2;
    case DDS_OP_VAL_4BY: case DDS_OP_VAL_ENU: return 4;
    case DDS_OP_VAL_8BY: return 8;
    default: return 0;
    }
  }
  // The 32-bit word at pos_ (0 past the end).
  [[nodiscard]] uint64_t word() const {
    if (pos_ + 4 > size_) return 0;
    uint32_t v;
    std::memcpy(&v, d_ + pos_, 4);
    return v;
  }
  void align(uint64_t a) { pos_ = (pos_ + a - 1) / a * a; }

  const uint8_t *d_;
  uint32_t size_;
  uint64_t pos_ = 4;
};

std::string checkNestedMembersPresent(const uint8_t *d, uint32_t size, const uint32_t *ops) {
  if ((ops[0] & DDS_OP_MASK) != DDS_OP_DLC || size < 4) return "";
  uint32_t len;
  std::memcpy(&len, d, 4);
  return MemberWalk(d, size).walk(ops, 4 + static_cast<uint64_t>(len), 0);
}

} // namespace

struct CdrType::Impl {
  ddsi_sertype_default type{};
  Format format = Format::Plain;
  std::vector<ddsi_sertype_default_desc_key_t> keys;
};

CdrType::CdrType(const dds_topic_descriptor_t &desc) : impl_(std::make_unique<Impl>()) {
  // The fields of ddsi_sertype_default that the stream functions read, filled as Cyclone's own
  // ddsi_sertype_default_init (not exported by libddsc) fills them from the descriptor.
  ddsi_sertype_default &st = impl_->type;
  st.type.size = desc.m_size;
  st.type.align = desc.m_align;
  st.type.flagset = desc.m_flagset;
  impl_->keys.resize(desc.m_nkeys);
  for (uint32_t i = 0; i < desc.m_nkeys; ++i) impl_->keys[i] = {desc.m_keys[i].m_offset, desc.m_keys[i].m_idx};
  st.type.keys.nkeys = desc.m_nkeys;
  st.type.keys.keys = impl_->keys.data();
  st.type.ops.nops = dds_stream_countops(desc.m_ops, desc.m_nkeys, desc.m_keys);
  st.type.ops.ops = const_cast<uint32_t *>(desc.m_ops);
  impl_->format = formatOf(desc.m_ops);
  st.encoding_format = impl_->format == Format::Plain       ? 0
                       : impl_->format == Format::Delimited ? 1
                                                            : 2; // CDR_ENC_FORMAT_*
  st.write_encoding_version = 2;
  if (!(desc.m_flagset & DDS_TOPIC_NO_OPTIMIZE)) {
    st.opt_size_xcdr1 = impl_->format == Format::Plain ? dds_stream_check_optimize(&st.type, 1) : 0;
    st.opt_size_xcdr2 = dds_stream_check_optimize(&st.type, 2);
  }
}

CdrType::~CdrType() = default;

size_t CdrType::sampleSize() const { return impl_->type.type.size; }

std::string CdrType::decode(const uint8_t *data, size_t size, void *sample) const {
  if (size < 4) return fmt::format("payload: {} bytes (expected a 4-byte encapsulation header and data)", size);
  if (size > UINT32_MAX) return fmt::format("payload: {} bytes (too large)", size);
  const uint16_t id = static_cast<uint16_t>((data[0] << 8) | data[1]);
  const uint32_t padding = data[3] & 3u;
  uint32_t xcdr = 0;
  Format format = Format::Plain;
  bool little = false;
  switch (id) {
  case kCdrBe: case kCdrLe: xcdr = 1; format = Format::Plain; break;
  case kPlCdrBe: case kPlCdrLe: xcdr = 1; format = Format::ParameterList; break;
  case kCdr2Be: case kCdr2Le: xcdr = 2; format = Format::Plain; break;
  case kDCdr2Be: case kDCdr2Le: xcdr = 2; format = Format::Delimited; break;
  case kPlCdr2Be: case kPlCdr2Le: xcdr = 2; format = Format::ParameterList; break;
  default: return fmt::format("encapsulation: identifier 0x{:04x} (unknown)", id);
  }
  little = (id & 1u) != 0;
  if (format != impl_->format)
    return fmt::format("encapsulation: identifier 0x{:04x} does not match the type's extensibility", id);
  const uint32_t body = static_cast<uint32_t>(size - 4);
  if (padding > body) return fmt::format("encapsulation: {} padding bytes in {} bytes of data", padding, body);
  // Normalising works in place (byte swapping): on a copy, aligned as Cyclone's receive buffers are.
  std::vector<uint64_t> copy((body + 7) / 8 + 1);
  std::memcpy(copy.data(), data + 4, body);
  uint32_t actual = 0;
  const bool swap = little != (DDSRT_ENDIAN == DDSRT_LITTLE_ENDIAN);
  if (!dds_stream_normalize(copy.data(), body - padding, swap, xcdr, &impl_->type, false, &actual))
    return fmt::format("CDR: {} bytes of XCDR{} rejected by dds_stream_normalize (malformed for {})", body - padding,
                       xcdr, "the topic type");
  if (xcdr == 2 && impl_->format == Format::Delimited)
    if (auto bad = checkNestedMembersPresent(reinterpret_cast<const uint8_t *>(copy.data()), actual,
                                             impl_->type.type.ops.ops);
        !bad.empty())
      return bad;
  dds_istream_t is;
  dds_istream_init(&is, actual, copy.data(), xcdr);
  dds_stream_read_sample(&is, sample, &impl_->type);
  dds_istream_fini(&is);
  return "";
}

void CdrType::release(void *sample) const {
  dds_stream_free_sample(sample, impl_->type.type.ops.ops);
  std::memset(sample, 0, impl_->type.type.size);
}

std::vector<uint8_t> CdrType::encode(const void *sample) const {
  dds_ostream_t os;
  dds_ostream_init(&os, 0, 2);
  if (!dds_stream_write_sample(&os, sample, &impl_->type)) {
    dds_ostream_fini(&os);
    throw std::invalid_argument("CDR: the sample cannot be serialized (a bound exceeded)");
  }
  const uint16_t id = impl_->format == Format::Plain       ? kCdr2Le
                      : impl_->format == Format::Delimited ? kDCdr2Le
                                                           : kPlCdr2Le;
  const uint32_t pad = (4 - os.m_index % 4) % 4;
  std::vector<uint8_t> out(4 + static_cast<size_t>(os.m_index) + pad, 0);
  out[0] = static_cast<uint8_t>(id >> 8);
  out[1] = static_cast<uint8_t>(id & 0xff);
  out[3] = static_cast<uint8_t>(pad);
  if (os.m_index) std::memcpy(out.data() + 4, os.m_buffer, os.m_index);
  dds_ostream_fini(&os);
  return out;
}

} // namespace ici::dds
